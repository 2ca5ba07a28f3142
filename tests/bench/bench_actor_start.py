"""Actor processes starting and restarting: the wall time until every worker of a supervisor
has joined the learner, the CPU the supervisor's processes spent on it, and the time a worker
killed outright takes to be back (its replacement joined), beside a collection-only learner
(`basic`, learning never starts). Run it on a base commit and on the working tree with
compare.py to see a change side by side:

    python tests/bench/bench_actor_start.py --workers 2 4 --rounds 2
    python tests/bench/compare.py --base HEAD~1 --script-here -- bench_actor_start.py --workers 4
"""
from __future__ import annotations

import argparse
import os
import queue
import signal
import subprocess
import sys
import tempfile
import threading
import time

sys.path.insert(0, os.path.dirname(__file__))
sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))  # the project before tests/learner/
from harness import report  # noqa: E402
from procs import children, cmdline, descendants  # noqa: E402

TICK = os.sysconf("SC_CLK_TCK")


def workers_of(supervisor: int) -> list:
    """The processes below the supervisor that run a game engine: its workers, however they
    were started (spawned by it, or forked by a server of its own)."""
    return [p for p in descendants(supervisor) if any("vizdoom" in cmdline(c) for c in children(p))]


def cpu_s(pid: int) -> float:
    """A process's CPU so far, with that of its children it has waited for."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            f = fh.read().rsplit(")", 1)[1].split()
        return sum(int(x) for x in f[11:15]) / TICK  # utime stime cutime cstime
    except OSError:
        return 0.0


def lines_of(proc: subprocess.Popen) -> queue.Queue:
    q: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [q.put(line) for line in proc.stdout], daemon=True).start()
    return q


def wait_joined(q: queue.Queue, n: int, timeout: float) -> None:
    deadline, joined = time.monotonic() + timeout, 0
    while joined < n:
        line = q.get(timeout=max(0.1, deadline - time.monotonic()))
        joined += "joined run" in line


def one(workers: int, port: int, root: str) -> dict:
    learner = subprocess.Popen([sys.executable, "-m", "learner", "--env.scenario", "basic", "--env.frame_skip", "4",
                                "--env.max_episode_frames", "0", "--dqn.learning_starts", "1000000000",
                                "--run.total_observations", "1000000000", "--run.evaluate", "false",
                                "--run.run_root", root, "--service.port", str(port)],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(8)  # the learner bound (it imports torch first)
    t0 = time.monotonic()
    actors = subprocess.Popen([sys.executable, "-m", "actor", "--learner", f"tcp://127.0.0.1:{port}",
                               "--workers", str(workers)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        q = lines_of(actors)
        wait_joined(q, workers, 120)
        start_s = time.monotonic() - t0
        start_cpu = cpu_s(actors.pid) + sum(cpu_s(c) for c in descendants(actors.pid))
        victim = workers_of(actors.pid)[0]
        t1 = time.monotonic()
        os.kill(victim, signal.SIGKILL)
        wait_joined(q, 1, 120)
        return {"workers": workers, "all_joined_s": start_s, "start_cpu_s": start_cpu,
                "restart_s": time.monotonic() - t1}
    finally:
        for p in (actors, learner):
            p.send_signal(signal.SIGTERM)
        for p in (actors, learner):
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                p.kill()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workers", type=int, nargs="+", default=[2, 4], help="supervisor sizes to time (default 2 4)")
    ap.add_argument("--rounds", type=int, default=1, help="times each size is timed (default 1)")
    ap.add_argument("--port", type=int, default=17900, help="the learner's base port (it takes 4 from there)")
    a = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-actor-start-") as tmp:
        for r in range(a.rounds):
            for w in a.workers:
                row = one(w, a.port, os.path.join(tmp, f"{r}-{w}"))
                rows.append(dict(row, round=r + 1))
                print(row, flush=True)
    report("actor start-up and restart", rows)


if __name__ == "__main__":
    main()
