"""The replay memory at scale, on real frames, beside a peer, in one run:

1. codecs on real ViZDoom frames (the DeathMatch and `basic` presets' settings and the
   thesis's DeathMatch): the bytes kept, pack and unpack cost per frame, and the entropy of the
   frames after the best simple predictor (the floor no lossless codec of this kind goes under);
2. memory per transition of a full memory at 10^5 (and 10^6 with --big), plain and packed, for
   the presets' settings (history 4, 1 new frame per transition) and the thesis's (history 6, 6
   new frames): the frame ring (counted: packed block sizes) and every per-transition array;
3. sampling at 10^6 slots: batches/s of uniform and prioritized draws (slots and importance
   weights), and of priority updates, batch 32 and 512, beside cpprb's PrioritizedReplayBuffer
   (C++ sum tree) at the same capacity; and whole batches (stacks built) of the preset's
   settings at 10^5, plain and packed;
4. a snapshot of the full memory written (the loop's pause, the background write, the file)
   while the loop goes on writing a frame a millisecond (its longest write; the blocks a raw
   ring's snapshot copied for them), and read back.

    python tests/bench/bench_replay.py [--big] [--seconds 2]

Prints tables and one JSON line. Needs the machine to itself; cpprb (pip install cpprb) for
the peer's figures (pip install -e ".[bench]"; skipped without it).
"""
import argparse
import json
import os
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(os.path.dirname(HERE)))

from actor.env import DoomEnv  # noqa: E402
from common import frame_codec  # noqa: E402
from common.config import EnvConfig  # noqa: E402
from learner.algos.dqn.compressed_replay import CompressedReplayMemory  # noqa: E402
from learner.algos.dqn.priorities import Priorities  # noqa: E402
from learner.algos.dqn.replay import ReplayMemory  # noqa: E402

SETTINGS = {  # name: (env config, history, new frames per transition)
    "deathmatch preset": (EnvConfig(scenario="deathmatch", frame_skip=4, action_repeat=1, history=4), 4, 1),
    "basic preset": (EnvConfig(scenario="basic", frame_skip=4, action_repeat=1, history=4), 4, 1),
    "deathmatch thesis": (EnvConfig(scenario="deathmatch"), 6, 6),
}


def real_frames(cfg: EnvConfig, n: int, seed: int = 5) -> np.ndarray:
    """n frames of random play, as an actor sends them."""
    env, rng = DoomEnv(cfg, seed=seed), np.random.default_rng(seed)
    out = [env.reset()]
    while sum(len(f) for f in out) < n:
        step = env.step(int(rng.integers(0, env.n_actions)))
        out.append(step.frames if not (step.terminal or step.truncated) else env.reset())
    env.close()
    return np.concatenate(out)[:n]


def entropy_bits(frames: np.ndarray) -> float:
    """Bits per pixel of the residuals of the median edge detector (LOCO-I's predictor)."""
    f = frames.astype(np.int16)
    x, left, up, corner = f[:, 1:, 1:], f[:, 1:, :-1], f[:, :-1, 1:], f[:, :-1, :-1]
    lo, hi = np.minimum(left, up), np.maximum(left, up)
    pred = np.where(corner >= hi, lo, np.where(corner <= lo, hi, left + up - corner))
    counts = np.bincount(((x - pred) % 256).reshape(-1).astype(np.int64), minlength=256) / x.size
    counts = counts[counts > 0]
    return float(-(counts * np.log2(counts)).sum())


def codecs(frames: dict) -> dict:
    out = {}
    print("\n1. codecs on real frames (60x80, 2400 frames each)")
    print(f"  {'frames':18s} {'codec':5s} {'block':>5s} {'kept':>6s} {'pack us/frame':>14s} {'unpack us/frame':>16s}")
    for name, fr in frames.items():
        out[name] = {"entropy_bits_per_pixel": round(entropy_bits(fr), 2)}
        for codec, block in frame_codec.BLOCK_FRAMES.items():
            blocks = [np.ascontiguousarray(fr[i:i + block]) for i in range(0, len(fr) // block * block, block)]
            t = time.perf_counter()
            packed = [frame_codec.pack(codec, b) for b in blocks]
            t_pack = time.perf_counter() - t
            t = time.perf_counter()
            for p, b in zip(packed, blocks):
                frame_codec.unpack(codec, p, b.shape)
            t_unpack = time.perf_counter() - t
            n = len(blocks) * block
            kept = sum(map(len, packed)) / (n * fr[0].nbytes)
            out[name][codec] = {"kept": round(kept, 3), "pack_us": round(t_pack / n * 1e6, 1),
                                "unpack_us": round(t_unpack / n * 1e6, 1)}
            print(f"  {name:18s} {codec:5s} {block:5d} {kept:6.3f} {t_pack / n * 1e6:14.1f} {t_unpack / n * 1e6:16.1f}")
        print(f"  {name:18s} entropy after prediction: {out[name]['entropy_bits_per_pixel']} bits/pixel "
              f"(kept >= {out[name]['entropy_bits_per_pixel'] / 8:.2f} for a codec of order 0)")
    return out


def filled(kind: str, capacity: int, history: int, per_step: int, frames: np.ndarray, prioritized: bool,
           write: bool = True):
    """A memory of `capacity` transitions, full: its frame ring written with real frames (for a
    packed ring, each distinct real block packed once and its size counted for every slot that
    holds it: the accounting of a ring of such frames, without packing 10^6 of them), and its
    transitions pointing at frames still in the ring. write=False leaves a plain ring unwritten
    (its size is its shape's: only the accounting is asked for)."""
    kw = {"priorities": Priorities(capacity) if prioritized else None}
    if kind == "plain":
        m = ReplayMemory(capacity, history, frames.shape[1:], per_step, **kw)
    else:
        m = CompressedReplayMemory(capacity, history, frames.shape[1:], per_step, codec=kind, **kw)
    fc = m.frame_capacity
    if kind == "plain":
        for at in range(0, fc * write, len(frames)):
            m.frames[at:at + len(frames)] = frames[:fc - at]
    else:
        b = m.block
        distinct = [frame_codec.pack(kind, frames[i:i + b]) for i in range(0, len(frames) // b * b, b)]
        for i in range(len(m.blocks)):
            m.ring.store(i, distinct[i % len(distinct)])
    m.next_frame_id = fc
    first = fc - capacity * per_step - history
    ids = first + np.arange(capacity)[:, None] * per_step + np.arange(history)[None, :]
    m.state_ids[:], m.next_ids[:] = ids, ids + per_step
    m.actions[:] = np.arange(capacity) % 3
    m.serials[:] = np.arange(capacity)
    m.size = m.added = capacity
    if prioritized:
        m.priorities.tree.set(np.arange(capacity), np.random.default_rng(0).random(capacity) + 0.01)
    return m


def per_transition_bytes(m) -> dict:
    arrays = sum(getattr(m, k).nbytes for k in ("state_ids", "next_ids", "actions", "rewards", "terminals",
                                                "truncations", "origins", "serials", "next_slots", "next_serials"))
    tree = m.priorities.tree.nbytes if m.priorities is not None else 0
    return {"frames": m.frame_bytes() / m.capacity, "arrays": arrays / m.capacity, "sum_tree": tree / m.capacity}


def memory(frames: dict, capacities: list) -> dict:
    out = {}
    print("\n2. memory per transition, full memory (bytes; frame ring + per-transition arrays + sum tree)")
    for name, per_step, history in (("deathmatch preset", 1, 4), ("deathmatch thesis", 6, 6)):
        for capacity in capacities:
            for kind in ("plain", "lz4", "zlib"):
                if kind == "plain":  # its ring's size is its shape's (10^6 of the thesis's would not fit here)
                    m = filled(kind, capacity, history, per_step, frames[name][:64, :1, :1], True, write=False)
                    b = dict(per_transition_bytes(m), frames=m.frame_capacity * frames[name][0].nbytes / capacity)
                else:
                    m = filled(kind, capacity, history, per_step, frames[name], prioritized=True)
                    b = per_transition_bytes(m)
                total = sum(b.values())
                out[f"{name} {capacity} {kind}"] = round(total)
                print(f"  {name:18s} {capacity:>9,d} {kind:5s} {total / 1e3:7.2f} KB  (frames {b['frames'] / 1e3:.2f}, "
                      f"arrays {b['arrays']:.0f} B, tree {b['sum_tree']:.0f} B)")
                del m
    return out


def rate(fn, seconds: float) -> float:
    fn()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        fn()
        n += 1
    return n / (time.perf_counter() - t0)


def sampling(frames: dict, seconds: float) -> dict:
    out = {}
    capacity = 10**6
    print(f"\n3. draws per second at {capacity:,} slots (one core)")
    tiny = frames["deathmatch preset"][:64, :1, :1]  # the draw does not look at frames
    uniform = filled("plain", capacity, 4, 1, tiny, prioritized=False)
    ranked = filled("plain", capacity, 4, 1, tiny, prioritized=True)
    rng = np.random.default_rng(1)
    try:
        import cpprb
    except ImportError:
        cpprb = None
        print("  (cpprb is not installed: pip install cpprb for the peer's figures)")
    if cpprb is not None:
        peer = cpprb.PrioritizedReplayBuffer(capacity, {"slot": {"dtype": np.int64}}, alpha=0.6, eps=1e-6)
        for i in range(0, capacity, 100_000):
            peer.add(slot=np.arange(i, i + 100_000))
        peer.update_priorities(np.arange(capacity), rng.random(capacity) + 0.01)
    for batch in (32, 512):
        td = rng.normal(size=batch)
        def draw():
            return ranked.priorities.weights(ranked.sample_indices(batch), capacity, 0.4)

        def update():
            ranked.update_priorities(rng.integers(0, capacity, batch), td)

        def step():  # what a training step does: the last batch's priorities, then a draw
            update()
            draw()

        row = {"uniform draw": rate(lambda: uniform.sample_indices(batch), seconds),
               "prioritized draw + weights": rate(draw, seconds), "priority update": rate(update, seconds),
               "update, then draw": rate(step, seconds)}
        if cpprb is not None:
            def peer_update():
                peer.update_priorities(rng.integers(0, capacity, batch), np.abs(td) + 1e-6)

            def peer_step():
                peer_update()
                peer.sample(batch, beta=0.4)

            row["cpprb draw + weights"] = rate(lambda: peer.sample(batch, beta=0.4), seconds)
            row["cpprb priority update"] = rate(peer_update, seconds)
            row["cpprb update, then draw"] = rate(peer_step, seconds)
        for k, v in row.items():
            print(f"  batch {batch:3d}  {k:28s} {v:10,.0f} /s")
        if cpprb is not None:
            print(f"  batch {batch:3d}  ours / cpprb: draws {row['prioritized draw + weights'] / row['cpprb draw + weights']:.2f}x, "
                  f"updates {row['priority update'] / row['cpprb priority update']:.2f}x, "
                  f"update then draw {row['update, then draw'] / row['cpprb update, then draw']:.2f}x")
        out[batch] = {k: round(v) for k, v in row.items()}
    print("\n   whole batches (stacks built), the deathmatch preset's settings at 100,000 transitions")
    for kind in ("plain", "lz4", "zlib"):
        m = filled(kind, 100_000, 4, 1, frames["deathmatch preset"], prioritized=False)
        for batch in (32, 512):
            r = rate(lambda: m.sample(batch, n_step=3), seconds)
            out[f"batch {batch} {kind}"] = round(r, 1)
            print(f"  batch {batch:3d}  {kind:5s} {r:8.1f} batches/s")
        del m
    return out


def snapshots(frames: dict, capacity: int, kinds=("plain", "zlib")) -> dict:
    """The full memory's snapshot through the learner's own writer: the loop's pause (what
    save(background=True) takes before it returns), the write, and the restore."""
    from common.checkpoint import load_arrays
    from learner.run.runstate import RunState

    out = {}
    print(f"\n4. snapshots of a full memory of {capacity:,} transitions (the deathmatch preset's settings)")
    for kind in kinds:
        m = filled(kind, capacity, 4, 1, frames["deathmatch preset"], prioritized=True)
        shape = m.frames.shape[1:]
        with tempfile.TemporaryDirectory(dir=os.environ.get("TMPDIR", "/var/tmp")) as run:
            state = RunState(run)
            t0 = time.perf_counter()
            snap = m.snapshot(streamed=True)
            state.save("ckpt.pt", {"x": 1}, snap, background=True)
            paused = time.perf_counter() - t0
            # the loop goes on meanwhile, writing a frame every millisecond: its longest write
            one, longest, k = frames["deathmatch preset"][:1], 0.0, 0
            while state.writer.busy:
                t1 = time.perf_counter()
                m.add_frames(one)
                longest = max(longest, time.perf_counter() - t1)
                k += 1
                time.sleep(0.001)
            written = time.perf_counter() - t0
            copied = getattr(snap.get("frames"), "copied", 0)
            del snap
            ref = state.load_latest()["replay_snapshot"]
            path = os.path.join(state.ckpt_dir, ref["file"])
            size = os.path.getsize(path)
            del m  # a resumed learner holds one memory, not two
            t0 = time.perf_counter()
            back = CompressedReplayMemory(capacity, 4, shape, 1, codec=kind, priorities=Priorities(capacity)) \
                if kind != "plain" else ReplayMemory(capacity, 4, shape, 1, priorities=Priorities(capacity))
            back.restore(load_arrays(path, ref["sha256"]))
            restored = time.perf_counter() - t0
        out[kind] = {"loop_pause_s": round(paused, 2), "write_s": round(written, 1), "file_gb": round(size / 1e9, 2),
                     "restore_s": round(restored, 1), "frames_written_meanwhile": k,
                     "longest_frame_write_ms": round(longest * 1e3, 1), "blocks_copied": copied}
        print(f"  {kind:5s} loop paused {paused:5.2f} s, written in {written:5.1f} s, {size / 1e9:5.2f} GB, "
              f"restored in {restored:5.1f} s; meanwhile {k:,} frames written, the longest write "
              f"{longest * 1e3:.1f} ms, {copied} blocks copied for them")
        del back
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--big", action="store_true", help="also 10^6 transitions in parts 2 and 4 (about 10 GB)")
    p.add_argument("--seconds", type=float, default=2.0, help="seconds per rate measured")
    p.add_argument("--parts", default="1234", help="which parts to run (default: all four)")
    p.add_argument("--snapshot-kinds", default="plain,zlib", help="the memories part 4 snapshots (default: plain,zlib)")
    args = p.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    frames = {name: real_frames(cfg, 2400) for name, (cfg, _, _) in SETTINGS.items()}
    parts = {"1": ("codecs", lambda: codecs(frames)), "2": ("memory", lambda: memory(frames, [10**5] + [10**6] * args.big)),
             "3": ("sampling", lambda: sampling(frames, args.seconds)),
             "4": ("snapshots", lambda: snapshots(frames, 10**6 if args.big else 10**5, args.snapshot_kinds.split(",")))}
    result = {name: run() for key, (name, run) in parts.items() if key in args.parts}
    print(json.dumps(result))


if __name__ == "__main__":
    main()
