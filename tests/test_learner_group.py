"""A group of 2 learners (`--group.learners 2`: torchrun's agent starts both ranks; gloo on
loopback) trains DQN on basic to its budget with 2 actors given rank 0's address: rank 0 places
one on each rank, both ranks read experience and train, every update is the group's, and they
end with the same counters, the same weights and the same version."""
import os
import subprocess
import sys

import pytest
import torch

from common import checkpoint
from procs import metrics_rows, stop

pytestmark = pytest.mark.slow

SMALL = ["--env.scenario", "basic", "--env.max_episode_frames", "0", "--dqn.learning_starts", "200",
         "--dqn.batch_size", "16", "--dqn.replay_ratio", "0.25", "--run.publish_interval_s", "0.2",
         "--run.progress_interval_s", "0.5", "--run.evaluate", "false", "--service.policy_service", "false"]


def test_two_learners_train_as_one_each_with_its_own_actor(tmp_path, base_port):
    run = str(tmp_path / "run")
    env = {**os.environ, "GLOO_SOCKET_IFNAME": "lo"}
    learner = subprocess.Popen([sys.executable, "-m", "learner", *SMALL, "--run.total_observations", "1600",
                                "--run-dir", run, "--service.port", str(base_port), "--group.learners", "2",
                                "--group.port_stride", "4"],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    # both actors are given rank 0's address: rank 0 keeps the first and sends the second to rank 1
    actors = [subprocess.Popen([sys.executable, "-m", "actor", "--learner", f"tcp://127.0.0.1:{base_port}",
                                "--workers", "1"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
              for _ in range(2)]
    try:
        out, _ = learner.communicate(timeout=300)
        actor_rcs = [a.wait(60) for a in actors]
    finally:
        stop(learner, *actors)
    assert learner.returncode == 0, out[-4000:]
    assert actor_rcs == [0, 0]  # each left when its rank told it the run is over
    first, second = metrics_rows(run)[-1], metrics_rows(os.path.join(run, "rank1"))[-1]
    for key in ("charts/observations", "charts/frames", "charts/episodes", "charts/updates", "charts/weights_version"):
        assert first[key] == second[key], key  # the group's counters, on every rank
    assert first["charts/observations"] >= 1600 and first["charts/updates"] > 0
    # both ranks read their own actor's experience
    for rank_dir in (run, os.path.join(run, "rank1")):
        assert any(r["charts/actors"] == 1 for r in metrics_rows(rank_dir)), rank_dir
    a = checkpoint.load_latest(os.path.join(run, "checkpoints"))
    b = checkpoint.load_latest(os.path.join(run, "rank1", "checkpoints"))
    assert a["counters"] == b["counters"] | {"elapsed_s": a["counters"]["elapsed_s"]}
    assert a["run_id"] == b["run_id"] == "run"
    for key, tensor in a["algo"]["online"].items():
        assert torch.equal(tensor, b["algo"]["online"][key]), key
