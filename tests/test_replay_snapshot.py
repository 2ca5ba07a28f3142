"""--dqn.replay_snapshot: the replay memory travels with the checkpoint, so a resumed learner
trains at once instead of refilling it; a damaged snapshot is reported and ignored."""
import glob
import os
import sys

import numpy as np
import pytest
from conftest import run_cmd
from procs import metrics_rows

pytestmark = pytest.mark.slow

FLAGS = ["--env.scenario", "basic", "--env.max_episode_frames", "0", "--env.frame_skip", "4",
         "--dqn.learning_starts", "150", "--dqn.batch_size", "16", "--dqn.replay_snapshot", "true",
         "--run.progress_interval_s", "0.5", "--workers", "1"]


def rows(run_dir):
    return metrics_rows(run_dir)


def test_a_resumed_learner_keeps_its_replay_memory(tmp_path, base_port):
    train = [sys.executable, "-m", "doomfleet.cli", "train"]
    r = run_cmd([*train, *FLAGS, "--run.total_observations", "200", "--run.run_root", str(tmp_path),
                 "--service.port", str(base_port)], timeout=240)
    assert r.returncode == 0, r.stderr[-3000:]
    (run_dir,) = glob.glob(str(tmp_path / "basic__dqn__*"))
    kept = rows(run_dir)[-1]["replay/size"]
    assert kept >= 200
    snaps = glob.glob(os.path.join(run_dir, "checkpoints", "replay_*.npz"))
    assert len(snaps) == 1  # only the latest checkpoint's
    with np.load(snaps[0]) as z:  # its counters by name, one int64 each (common/replay_format.py)
        assert "counters" not in z.files and int(z["counters/size"]) == kept and z["counters/size"].shape == ()
    n = len(rows(run_dir))
    r = run_cmd([*train, "--resume", run_dir, "--run.total_observations", "260", "--service.port", str(base_port)],
                timeout=240)
    assert r.returncode == 0, r.stderr[-3000:]
    assert f"replay memory restored: {kept} transitions" in r.stderr
    resumed = rows(run_dir)[n:]
    assert resumed[0]["replay/size"] >= kept  # not refilled from empty
    assert resumed[-1]["run/updates"] > rows(run_dir)[n - 1]["run/updates"]  # it trained within 60 observations


def test_a_damaged_snapshot_is_reported_and_ignored(tmp_path, caplog):
    import logging

    from common.config import Config
    from learner.service import Learner
    from protos.experience import ObsSpec

    cfg = Config()
    cfg.env.scenario = "basic"
    cfg.dqn.replay_snapshot = True
    spec = ObsSpec(60, 80, 6, 6, 3)
    run_dir = tmp_path / "run"
    (run_dir / "checkpoints").mkdir(parents=True)
    first = Learner(cfg, str(run_dir), spec, ["MOVE_LEFT", "MOVE_RIGHT", "ATTACK"])
    replay = first.trainer.replay
    ids = replay.add_frames(np.zeros((12, 60, 80), "uint8"))
    replay.add(ids[:6], 1, -1.0, False, False, ids[6:])
    first.checkpoints.save()
    again = Learner(cfg, str(run_dir), spec, ["MOVE_LEFT", "MOVE_RIGHT", "ATTACK"], resume=True)
    assert len(again.trainer.replay) == 1  # restored
    (snap,) = glob.glob(str(run_dir / "checkpoints" / "replay_*.npz"))
    with open(snap, "r+b") as fh:
        fh.seek(os.path.getsize(snap) // 2)
        fh.write(b"\xff" * 64)
    with caplog.at_level(logging.ERROR, logger="learner"):
        damaged = Learner(cfg, str(run_dir), spec, ["MOVE_LEFT", "MOVE_RIGHT", "ATTACK"], resume=True)
    assert len(damaged.trainer.replay) == 0  # the weights and counters resume; the replay starts empty
    assert "replay snapshot not used" in caplog.text and "checksum" in caplog.text
