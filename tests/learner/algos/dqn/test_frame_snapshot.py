"""A raw frame ring's snapshot streamed while the loop writes the ring (frame_snapshot.py):
the file holds the ring as it was when the snapshot was taken, block by block, without a second
copy of the ring; blocks the loop was about to overwrite are the only ones copied."""

import numpy as np

from common import checkpoint
from learner.algos.dqn.frame_snapshot import BLOCK_FRAMES
from learner.algos.dqn.replay import ReplayMemory
from learner.run.runstate import RunState

H, W = 2, 3


def written(replay: ReplayMemory, n: int, start: int) -> None:
    """n more transitions of one frame each, each frame labelled by its id (mod 251)."""
    for i in range(start, start + n):
        ids = replay.add_frames(np.full((1, H, W), i % 251, np.uint8))
        replay.add([ids[0] - 1, ids[0]] if ids[0] else [0, 0], i % 3, 0.5, False, False, [ids[0], ids[0]],
                   origin=(1, i))


def ring(transitions: int = 5000) -> ReplayMemory:
    """A memory whose ring of 3.5 blocks has wrapped: its write cursor is at frame 1416, in block 1."""
    replay = ReplayMemory(2000, 2, (H, W), 1, frame_capacity=3 * BLOCK_FRAMES + BLOCK_FRAMES // 2)
    written(replay, transitions, 0)
    return replay


def test_the_streamed_frames_are_the_ring_as_it_was_while_the_loop_overwrites_it():
    replay = ring()
    want = replay.snapshot()["frames"].copy()
    snap = replay.snapshot(streamed=True)
    stream = snap["frames"]
    assert stream.shape == want.shape and stream.n_blocks == 4
    blocks = stream.blocks()
    parts = [next(blocks)]  # the writer has the first block; the loop now writes 1.5 blocks' frames
    written(replay, BLOCK_FRAMES * 3 // 2, 5000)
    assert stream.copied == 2  # blocks 1 and 2 (the ring's write cursor passed into them), not block 0
    parts += list(blocks)
    np.testing.assert_array_equal(np.concatenate(parts), want)
    assert not np.array_equal(replay.snapshot()["frames"], want)  # the ring did move on
    assert stream.closed
    written(replay, BLOCK_FRAMES, 9000)
    assert stream.copied == 2 and not replay.ring.streaming  # a finished snapshot is forgotten


def test_a_snapshot_written_in_the_background_restores_the_memory_as_it_was(tmp_path):
    replay = ring()
    plain = {k: v.copy() for k, v in replay.snapshot().items()}
    state = RunState(str(tmp_path), keep_checkpoints=2)
    state.save("ckpt.pt", {"x": 1}, replay.snapshot(streamed=True), background=True)
    written(replay, 2 * BLOCK_FRAMES, 5000)  # the loop goes on meanwhile
    state.writer.wait()
    saved = checkpoint.load_latest(state.ckpt_dir)
    arrays = state.replay_snapshot(saved)
    for k, v in plain.items():
        np.testing.assert_array_equal(np.asarray(arrays[k]), v, err_msg=k)
    fresh = ReplayMemory(2000, 2, (H, W), 1, frame_capacity=replay.frame_capacity)
    fresh.restore(arrays)
    np.testing.assert_array_equal(fresh.frames[:len(plain["frames"])], plain["frames"])
    assert not replay.ring.streaming or all(s.closed for s in replay.ring.streaming)


def test_a_write_that_fails_stops_the_stream(tmp_path):
    replay = ring()
    state = RunState(str(tmp_path), keep_checkpoints=2)
    open(state.ckpt_dir, "w").close()  # a file where the checkpoint folder should be
    snap = replay.snapshot(streamed=True)
    state.save("ckpt.pt", {"x": 1}, snap, background=True)
    state.writer.wait()
    assert state.writer.failures == 1 and snap["frames"].closed
    written(replay, 2 * BLOCK_FRAMES, 5000)
    assert snap["frames"].copied == 0
