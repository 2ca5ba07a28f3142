"""Process helpers for the fault tests and the soak benchmark (Linux /proc)."""
from __future__ import annotations

import os
import subprocess


def cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as fh:
            return fh.read().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def children(pid: int) -> list:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout.split()
    return [int(x) for x in out]


def actor_workers(supervisor_pid: int) -> list:
    """The worker processes of a `python -m actor` supervisor: the children of its fork server
    (actor/supervisor.py, workers_context)."""
    return [w for c in children(supervisor_pid) if "forkserver" in cmdline(c) for w in children(c)]


def descendants(pid: int) -> list:
    """Every process below pid, now."""
    out, todo = [], children(pid)
    while todo:
        c = todo.pop()
        out.append(c)
        todo += children(c)
    return out


def engines_of(pid: int) -> list:
    return [c for c in children(pid) if "vizdoom" in cmdline(c)]


def memory_kb(pid: int) -> dict:
    """{'rss': current, 'hwm': peak} resident memory of a process in kB ({} once it is gone)."""
    out = {}
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    out["rss"] = int(line.split()[1])
                elif line.startswith("VmHWM:"):
                    out["hwm"] = int(line.split()[1])
    except OSError:
        return {}
    return out


def alive(pid: int) -> bool:
    return os.path.exists(f"/proc/{pid}")


def runs(pid: int) -> bool:
    """Whether process pid runs: it exists and is no zombie (dead, waiting for its parent to reap it)."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            return fh.read().rsplit(b")", 1)[1].split()[0] not in (b"Z", b"X")
    except (OSError, IndexError):
        return False


def metrics_rows(run_dir: str) -> list:
    """The rows of a run's metrics.jsonl so far; a last line still being written is left out."""
    import json

    try:
        with open(os.path.join(run_dir, "metrics.jsonl")) as fh:
            lines = fh.read().splitlines()
    except OSError:
        return []
    out = []
    for line in lines:
        try:
            out.append(json.loads(line))
        except ValueError:
            pass  # torn: the learner is writing it now
    return out


def stop(*procs, timeout: float = 30.0) -> None:
    """SIGCONT and SIGTERM to each process still running, then SIGKILL what outlives timeout."""
    import signal

    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGCONT)  # a stopped process cannot act on SIGTERM
            p.send_signal(signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def learner_and_actors_to_the_end(learner_cmd: list, actor_cmd: list, timeout: float = 240) -> tuple:
    """Start a learner and an actor supervisor, wait for the learner to finish its budget and
    the actors to leave when told the run is over; ((returncode, output) of each). Whatever is
    still running at the end is killed."""
    learner = subprocess.Popen(learner_cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    actors = subprocess.Popen(actor_cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        out, _ = learner.communicate(timeout=timeout)
        actor_out, _ = actors.communicate(timeout=30)
    finally:
        for p in (learner, actors):
            if p.poll() is None:
                p.kill()
    return (learner.returncode, out), (actors.returncode, actor_out)
