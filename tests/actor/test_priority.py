"""--nice: actor workers and their game engines yield the CPU to the learner on the same host,
in their niceness and, where the kernel groups processes by session, in their session's (each
worker has its own: the session of the shell that started them keeps its priority)."""
import os
import subprocess
import sys
import time

from procs import actor_workers, engines_of, stop


def autogroup(pid="self"):
    with open(f"/proc/{pid}/autogroup") as fh:
        return fh.read().split()  # ["/autogroup-N", "nice", "K"]


def test_workers_and_their_engines_run_at_the_niceness_asked(tmp_path, base_port):
    ours = autogroup() if os.path.exists("/proc/self/autogroup") else None
    learner = subprocess.Popen([sys.executable, "-m", "learner", "--env.scenario", "basic", "--env.max_episode_frames",
                                "0", "--dqn.learning_starts", "1000000", "--run.total_observations", "1000000",
                                "--run.run_root", str(tmp_path), "--service.port", str(base_port)],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    actors = subprocess.Popen([sys.executable, "-m", "actor", "--learner", f"tcp://127.0.0.1:{base_port}", "--workers",
                               "1", "--nice", "7"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline, worker, engines = time.time() + 60, None, []
        while time.time() < deadline and not engines:
            workers = actor_workers(actors.pid)
            if workers:
                worker, engines = workers[0], engines_of(workers[0])
            time.sleep(0.3)
        assert engines, "the worker's game engine did not start"
        assert os.getpriority(os.PRIO_PROCESS, worker) == 7
        assert [os.getpriority(os.PRIO_PROCESS, e) for e in engines] == [7] * len(engines)
        assert os.getpriority(os.PRIO_PROCESS, learner.pid) == os.getpriority(os.PRIO_PROCESS, 0)  # left as it was
        if ours is not None:
            assert autogroup(worker)[-1] == "7" and autogroup(worker)[0] != ours[0]  # a session of its own
            assert autogroup() == ours  # ours (the learner's here) keeps its priority
    finally:
        stop(actors, learner)
