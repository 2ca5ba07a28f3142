"""The run state on its own: counters through a restart, weights versions that only go up,
checkpoints with a replay snapshot beside them, and background writes of a copy."""
import time

import numpy as np
import torch

from common.replay_format import ReplayCounters
from learner.run.runstate import RunState


def test_versions_go_up_and_survive_a_restart_even_past_the_last_checkpoint(tmp_path):
    rs = RunState(str(tmp_path))
    assert rs.next_version(updates=0) == 1 and rs.next_version(updates=50) == 50
    assert rs.next_version(updates=50) == 51
    again = RunState(str(tmp_path))
    again.restore({"version": 7, "observations": 100})  # an older checkpoint's counters
    assert again.c.version == 51 and again.c.observations == 100 and again.c.epoch == 0
    assert again.progress() == (100, 0, 51)


def test_each_learner_start_in_a_run_directory_is_counted_before_it_welcomes_anyone(tmp_path):
    assert [RunState(str(tmp_path)).count_start() for _ in range(3)] == [1, 2, 3]
    for damaged in ("not a number", "", "-3", str(2**70), "\xff\xfe"):  # counted on from the clock's ms
        (tmp_path / "learner_starts").write_text(damaged, encoding="latin-1")
        before_ms = time.time_ns() // 10**6
        start = RunState(str(tmp_path)).count_start()
        assert start > before_ms, (damaged, start)  # above every count a file could have held before
        assert RunState(str(tmp_path)).count_start() == start + 1  # and on from there


def test_elapsed_time_is_banked_into_the_counters(tmp_path):
    rs = RunState(str(tmp_path))
    rs.c.elapsed_s = 10.0
    assert rs.elapsed_s() >= 10.0
    rs.bank_time()
    assert rs.c.elapsed_s >= 10.0 and rs.elapsed_s() - rs.c.elapsed_s < 0.5


def test_a_checkpoint_with_its_replay_snapshot_and_only_the_latest_snapshot_kept(tmp_path):
    rs = RunState(str(tmp_path), keep_checkpoints=2)
    counters = ReplayCounters(next_frame_id=3, size=2, cursor=2, added=2, capacity=10, frame_capacity=3, history=1)
    arrays = {"frames": np.arange(12, dtype=np.uint8).reshape(3, 4), "counters": counters.to_array()}
    for i in range(3):
        rs.save(rs.periodic_name(updates=i), {"w": torch.full((2,), float(i))}, arrays)
    state = rs.load_latest()
    assert float(state["w"][0]) == 2.0
    np.testing.assert_array_equal(rs.replay_snapshot(state)["frames"], arrays["frames"])
    files = sorted(p.name for p in (tmp_path / "checkpoints").iterdir())
    assert sum(f.startswith("replay_") for f in files) == 1 and sum(f.startswith("ckpt_") and f.endswith(".pt") for f in files) == 2


def test_a_background_checkpoint_holds_a_copy_of_the_moment(tmp_path):
    rs = RunState(str(tmp_path))
    w = torch.zeros(3)
    rs.save("ckpt_000000000001_0000000001_1.pt", {"w": w}, background=True)
    w += 5  # training goes on while it is written
    rs.writer.wait()
    assert rs.load_latest()["w"].tolist() == [0.0, 0.0, 0.0]
