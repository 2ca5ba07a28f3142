"""A learner that stops reading (SIGSTOP for 8 s, the extreme of a slow learner): the actor
blocks on credits by the stated policy, its memory stays flat, nothing queues without bound,
and the learner reports how long its actors were held back once it runs again."""
import glob
import json
import os
import signal
import subprocess
import sys
import time

import pytest
from conftest import wait_until
from procs import actor_workers, memory_kb, metrics_rows, stop

pytestmark = pytest.mark.slow

# the learner never trains (learning_starts out of reach): it reads, so the only time its actor is
# held back is the stall's (no replay ratio paces it), without updates flat out beside the actor
FLAGS = ["--env.scenario", "basic", "--env.max_episode_frames", "0", "--dqn.learning_starts", "100000000",
         "--dqn.batch_size", "16", "--dqn.replay_ratio", "0", "--run.publish_interval_s", "0.2",
         "--run.progress_interval_s", "0.5", "--run.total_observations", "100000000"]


def rows(run_dir):
    return metrics_rows(run_dir)


def last(run_dir):
    return (rows(run_dir) or [{}])[-1]


def test_actors_block_on_a_stalled_learner_with_flat_memory_and_it_is_reported(tmp_path, base_port):
    root = str(tmp_path)
    learner = subprocess.Popen([sys.executable, "-m", "learner", *FLAGS, "--service.port", str(base_port),
                                "--run.run_root", root], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    actors = subprocess.Popen([sys.executable, "-m", "actor", "--learner", f"tcp://127.0.0.1:{base_port}",
                               "--workers", "1"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_until(lambda: glob.glob(os.path.join(root, "*", "metrics.jsonl")), 60, "the learner's metrics")
        (run_dir,) = glob.glob(os.path.join(root, "*"))
        wait_until(lambda: last(run_dir).get("run/observations", 0) > 300, 90, "experience flowing")
        (worker,) = actor_workers(actors.pid)
        before = rows(run_dir)[-1]
        assert before["actors/blocked_s"] < 5
        rss0 = memory_kb(worker)["rss"]
        learner.send_signal(signal.SIGSTOP)
        peak = rss0
        # the 8 s the learner stays stopped are the fault under test, not a wait for anything: the
        # worker's memory is sampled meanwhile, and how long it was held back is read afterwards
        # from the learner's own counters (blocked_s, below)
        for _ in range(16):
            time.sleep(0.5)
            peak = max(peak, memory_kb(worker)["rss"])
        learner.send_signal(signal.SIGCONT)
        assert actor_workers(actors.pid) == [worker]  # the same worker, not a restarted one
        assert peak - rss0 < 20_000, f"actor memory grew by {(peak - rss0) // 1024} MB while the learner was stopped"
        wait_until(lambda: rows(run_dir)[-1]["actors/blocked_s"] >= before["actors/blocked_s"] + 6, 20,
                   "the learner to report the time its actor was blocked")
        n = rows(run_dir)[-1]["run/observations"]
        wait_until(lambda: rows(run_dir)[-1]["run/observations"] > n + 100, 30, "experience to flow again")
        assert rows(run_dir)[-1]["actors/live"] == 1
        with open(os.path.join(run_dir, "actors.json")) as fh:
            (entry,) = json.load(fh)["actors"]
        assert entry["alive"] and entry["blocked_s"] >= 6 and entry["pid"] == worker, entry
    finally:
        stop(learner, actors)
