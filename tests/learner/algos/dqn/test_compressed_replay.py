"""The compressed replay memory (--dqn.replay_compress lz4|zlib) holds what the plain one holds:
fed the same streams (several actors, episodes ending, the frame ring wrapping many times), both
give the same transitions and the same batches, before and after a snapshot is restored (from
its packed blocks, or from a plain memory's frames); a damaged block is refused; and on real
ViZDoom frames zlib keeps under 0.8 of the bytes."""
import numpy as np
import pytest

from feeding import Fed
from learner.algos.dqn.assembler import Assembler
from common.frame_codec import pack, unpack
from learner.algos.dqn.compressed_replay import CompressedReplayMemory
from learner.algos.dqn.replay import ReplayMemory
from protos import decode, encode
from protos.experience import ObsSpec, expected_frames

H, W, HISTORY, PER_STEP = 6, 8, 3, 2
SPEC = ObsSpec(H, W, HISTORY, PER_STEP, 3)


def streams(seed: int, chunks: int):
    """Chunks of 3 actors' episodes, interleaved, with frames that drift as a game's do."""
    rng = np.random.default_rng(seed)
    state = {a: {"episode": 100 * a, "seq": 0, "image": rng.integers(0, 256, (H, W))} for a in range(3)}
    for _ in range(chunks):
        a = int(rng.integers(0, 3))
        s = state[a]
        first, n = s["seq"] == 0, int(rng.integers(1, 6))
        terminal = bool(rng.random() < 0.15)
        frames = []
        for _ in range(expected_frames(n, first, terminal, SPEC)):
            s["image"] = (s["image"] + rng.integers(-2, 3, (H, W))) % 256
            frames.append(s["image"].astype(np.uint8))
        meta = {"actor_id": f"a{a}", "episode_id": s["episode"], "seq": s["seq"], "first": first, "terminal": terminal,
                "truncated": False, "n_steps": n, "policy_version": 0, "chunk": 0}
        rewards = rng.normal(size=n).astype(np.float32)
        arrays = {"frames": np.stack(frames) if frames else np.zeros((0, H, W), np.uint8), "actions": rng.integers(0, 3, n).astype(np.int32), "rewards": rewards,
                  "raw_rewards": rewards}
        yield decode(encode("experience", meta, arrays))
        s["seq"] += 1
        if terminal:
            s["episode"], s["seq"] = s["episode"] + 1, 0


CODECS = [("lz4", 8), ("zlib", 1), ("zlib", 3)]  # (codec, frames per block)


def compressed(codec, block):
    return CompressedReplayMemory(60, HISTORY, (H, W), PER_STEP, seed=3, frame_capacity=96, codec=codec, block=block)


def pair(codec, block):
    return ReplayMemory(60, HISTORY, (H, W), PER_STEP, seed=3, frame_capacity=96), compressed(codec, block)


def same(a: dict, b: dict):
    assert set(a) == set(b)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def every_transition(replay):
    idx = np.arange(len(replay))
    return replay.gather(idx[replay._valid(idx)])


@pytest.mark.parametrize("codec", ["lz4", "zlib"])
def test_packing_gives_back_the_frames_exactly_and_refuses_a_damaged_block(codec):
    rng = np.random.default_rng(0)
    for frames in (rng.integers(0, 256, (8, H, W), dtype=np.uint8), np.zeros((8, H, W), np.uint8),
                   np.full((8, H, W), 255, np.uint8)):
        np.testing.assert_array_equal(unpack(codec, pack(codec, frames), frames.shape), frames)
    good = pack(codec, np.zeros((8, H, W), np.uint8))
    for bad in (good[:-3], good + b"more", b"\xff" * 40, b"", pack(codec, np.zeros((9, H, W), np.uint8))):
        with pytest.raises(ValueError):
            unpack(codec, bad, (8, H, W))


@pytest.mark.parametrize("codec,block", CODECS)
def test_the_compressed_memory_holds_and_samples_what_the_plain_one_does(codec, block):
    plain, packed = pair(codec, block)
    feeds = [Fed(Assembler(m, SPEC), SPEC) for m in (plain, packed)]
    for i, msg in enumerate(streams(seed=1, chunks=400)):
        for f in feeds:
            f.add(msg)
        if i % 37 == 36:  # at every phase of the block being filled and of the ring's wrap
            same(every_transition(plain), every_transition(packed))
            same(plain.sample(16, n_step=3, gamma=0.9), packed.sample(16, n_step=3, gamma=0.9))
    assert plain.next_frame_id > 10 * plain.frame_capacity  # the ring wrapped many times
    assert packed.frame_capacity == plain.frame_capacity


@pytest.mark.parametrize("codec,block", CODECS)
@pytest.mark.parametrize("source", ["packed", "plain"])
def test_a_snapshot_restores_mid_block_and_goes_on_alike(codec, block, source, tmp_path):
    """From the compressed memory's own snapshot, read back from its file as the learner reads
    it (the frames mapped, not copied: its blocks as they were), or from a plain memory's
    (packed on restoring): either way it then goes on as the plain memory does."""
    from common.checkpoint import load_arrays, save_arrays

    plain, packed = pair(codec, block)
    feeds = [Fed(Assembler(m, SPEC), SPEC) for m in (plain, packed)]
    msgs = list(streams(seed=2, chunks=300))
    split = 0
    while split < 200 or packed.next_frame_id % 8 == 0:  # wrapped, and inside a block of lz4's
        for f in feeds:
            f.add(msgs[split])
        split += 1
    assert packed.next_frame_id > packed.frame_capacity
    snap = (packed if source == "packed" else plain).snapshot()
    assert ("frames" in snap) == (source == "plain")
    digest = save_arrays(str(tmp_path), "replay.npz", snap)
    restored = compressed(codec, block)
    restored.restore(load_arrays(str(tmp_path / "replay.npz"), digest, mapped=("frames", "frame_blocks")))
    restored.rng.bit_generator.state = plain.rng.bit_generator.state
    again = Fed(Assembler(restored, SPEC), SPEC)
    again.gate = feeds[1].gate  # the gate's streams go on; only the memory was restored
    for msg in msgs[split:]:
        feeds[0].add(msg)
        again.add(msg)
    same(every_transition(plain), every_transition(restored))
    same(plain.sample(32), restored.sample(32))
    # and a plain memory takes the compressed one's snapshot
    back = ReplayMemory(60, HISTORY, (H, W), PER_STEP, seed=3, frame_capacity=96)
    back.restore(restored.snapshot())
    same(every_transition(plain), every_transition(back))


def test_a_snapshot_with_a_damaged_block_is_refused_and_leaves_the_memory_untouched():
    plain, packed = pair("zlib", 1)
    feed = Fed(Assembler(packed, SPEC), SPEC)
    for msg in streams(seed=4, chunks=50):
        feed.add(msg)
    snap = packed.snapshot()
    data = bytearray(b"".join(snap["frame_blocks"]))
    data[len(data) // 2] ^= 0xFF
    damaged = dict(snap, frame_blocks=np.frombuffer(bytes(data), np.uint8))
    fresh = compressed("zlib", 1)
    with pytest.raises(ValueError):
        fresh.restore(damaged)
    assert len(fresh) == 0 and fresh.next_frame_id == 0
    with pytest.raises(ValueError):  # sizes that do not add up to the data
        fresh.restore(dict(snap, frame_block_sizes=snap["frame_block_sizes"] + 1))


@pytest.mark.parametrize("scenario", ["basic", "deathmatch"])
def test_real_frames_take_a_fraction_of_their_size(scenario):
    """Frames of the real game, as the actors send them: zlib keeps them in under 0.8 of the
    bytes (measured: 0.69-0.74; BENCHMARKS.md)."""
    from actor.env import DoomEnv
    from common.config import EnvConfig

    env = DoomEnv(EnvConfig(scenario=scenario, frame_skip=4, action_repeat=1, history=4), seed=5)
    rng = np.random.default_rng(5)
    frames = [env.reset()]
    while sum(len(f) for f in frames) < 400:
        step = env.step(int(rng.integers(0, env.n_actions)))
        frames.append(step.frames if not (step.terminal or step.truncated) else env.reset())
    env.close()
    frames = np.concatenate(frames)[:400]
    spec = env.obs_spec()
    memory = CompressedReplayMemory(400, 4, (spec.height, spec.width), 1, frame_capacity=400, codec="zlib")
    memory.add_frames(frames)
    np.testing.assert_array_equal(memory.ring.array(400), frames)
    assert memory.frame_bytes() < 0.8 * frames.nbytes, memory.frame_bytes() / frames.nbytes
