"""--nice: actor workers and their game engines yield the CPU to the learner on the same host,
in their niceness and, where the kernel groups processes by session, in their session's (each
worker has its own: the session of the shell that started them keeps its priority)."""
import os
import subprocess
import sys

from conftest import wait_until
from procs import actor_workers, engines_of, stop


def autogroup(pid="self"):
    """["/autogroup-N", "nice", "K"], or [] where the kernel shows none: the process is in the root
    group (autogroups off, or a sandbox whose sessions never got one; CI's does this), where
    niceness alone counts and the worker's write to its autogroup is refused."""
    try:
        with open(f"/proc/{pid}/autogroup") as fh:
            return fh.read().split()
    except FileNotFoundError:  # a kernel without sched_autogroup
        return []


def test_workers_and_their_engines_run_at_the_niceness_asked(tmp_path, base_port):
    ours = autogroup()
    learner = subprocess.Popen([sys.executable, "-m", "learner", "--env.scenario", "basic", "--env.max_episode_frames",
                                "0", "--dqn.learning_starts", "1000000", "--run.total_observations", "1000000",
                                "--run.run_root", str(tmp_path), "--service.port", str(base_port)],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    actors = subprocess.Popen([sys.executable, "-m", "actor", "--learner", f"tcp://127.0.0.1:{base_port}", "--workers",
                               "1", "--nice", "7"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        def worker_and_engines():
            workers = actor_workers(actors.pid)
            engines = workers and engines_of(workers[0])
            return (workers[0], engines) if engines else None

        worker, engines = wait_until(worker_and_engines, 60, "the worker's game engine to start")
        assert os.getpriority(os.PRIO_PROCESS, worker) == 7
        assert [os.getpriority(os.PRIO_PROCESS, e) for e in engines] == [7] * len(engines)
        assert os.getpriority(os.PRIO_PROCESS, learner.pid) == os.getpriority(os.PRIO_PROCESS, 0)  # left as it was
        theirs = autogroup(worker)
        if theirs:  # the kernel groups this worker by session: its own session's priority is lowered
            assert theirs[-1] == "7" and theirs[:1] != ours[:1]  # a session of its own
            assert autogroup() == ours  # ours (the learner's here) keeps its priority
    finally:
        stop(actors, learner)
