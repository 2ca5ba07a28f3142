"""--dqn.replay_snapshot: the replay memory travels with the checkpoint, so a resumed learner
trains at once instead of refilling it; a damaged snapshot is reported and ignored."""
import glob
import json
import os
import sys

import pytest

from conftest import run_cmd

pytestmark = pytest.mark.slow

FLAGS = ["--env.scenario", "basic", "--env.max_episode_frames", "0", "--env.frame_skip", "4",
         "--dqn.learning_starts", "150", "--dqn.batch_size", "16", "--dqn.replay_snapshot", "true",
         "--run.progress_interval_s", "0.5", "--workers", "1"]


def rows(run_dir):
    return [json.loads(line) for line in open(os.path.join(run_dir, "metrics.jsonl"))]


def test_a_resumed_learner_keeps_its_replay_memory_and_ignores_a_damaged_one(tmp_path, base_port):
    train = [sys.executable, "-m", "doomfleet.cli", "train"]
    r = run_cmd([*train, *FLAGS, "--run.total_observations", "200", "--run.run_root", str(tmp_path),
                 "--service.port", str(base_port)], timeout=240)
    assert r.returncode == 0, r.stderr[-3000:]
    (run_dir,) = glob.glob(str(tmp_path / "basic__dqn__*"))
    kept = rows(run_dir)[-1]["charts/replay_size"]
    assert kept >= 200
    snaps = glob.glob(os.path.join(run_dir, "checkpoints", "replay_*.npz"))
    assert len(snaps) == 1  # only the latest checkpoint's
    n = len(rows(run_dir))
    r = run_cmd([*train, "--resume", run_dir, "--run.total_observations", "260", "--service.port", str(base_port)],
                timeout=240)
    assert r.returncode == 0, r.stderr[-3000:]
    assert f"replay memory restored: {kept} transitions" in r.stderr
    resumed = rows(run_dir)[n:]
    assert resumed[0]["charts/replay_size"] >= kept  # not refilled from empty
    assert resumed[-1]["charts/updates"] > rows(run_dir)[n - 1]["charts/updates"]  # it trained within 60 observations
    (snap,) = glob.glob(os.path.join(run_dir, "checkpoints", "replay_*.npz"))
    with open(snap, "r+b") as fh:  # damage the snapshot the latest checkpoint names
        fh.seek(os.path.getsize(snap) // 2)
        fh.write(b"\xff" * 64)
    n = len(rows(run_dir))
    r = run_cmd([*train, "--resume", run_dir, "--run.total_observations", "320", "--service.port", str(base_port)],
                timeout=240)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "replay snapshot not used" in r.stderr and "checksum" in r.stderr
    assert rows(run_dir)[n]["charts/replay_size"] < kept  # started empty, refilling
