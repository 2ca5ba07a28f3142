"""The replay snapshot's format: the arrays a DQN replay memory is saved as beside a checkpoint
(`--dqn.replay_snapshot`), read back by the memory itself (learner/algos/dqn/replay.py), the
run state, and the audit (common/audit.py), each by name.

    counters/NAME int64 ()       each of ReplayCounters' counters by name (counters/next_frame_id,
                                 counters/size, ...), every one present, none other, none < 0
                                 (capacity, frame_capacity and history: none < 1)
    frames        uint8 (F, h, w) the frames still in the ring, F = min(next_frame_id, frame_capacity)
    state_ids, next_ids   int64 (size, history)  frame ids of each transition's stacks
    actions int64, rewards float32, terminals bool, truncations bool   (size,)
    origins       uint64 (size, 2)  (episode_id, step) each transition came from
    serials, next_slots, next_serials   int64 (size,)  the links of n-step returns (optional)
    priorities    float64 (size,)  p^alpha of each transition (with --dqn.prioritized; optional)
    priority_max  float64 (1,)     the largest p seen (with priorities)

A compressed memory (--dqn.replay_compress) keeps its frames packed instead of "frames":

    frame_codec        uint8 (n,)      the codec's name, ASCII (common/frame_codec.py)
    frame_block_sizes  int64 (B,)      bytes of each packed block of the ring, in slot order
                                       (0: never written), B = ceil(F / frames per block)
    frame_blocks       uint8 (sum,)    the packed blocks, one after another
    frame_staging      uint8 (k, h, w) the block being filled, raw: its first next_frame_id % k
                                       frames are newer than the packed block in its slot

Snapshots written before the counters were named hold them as one positional int64 array
"counters" (7,), in POSITIONAL's order; ReplayCounters.of reads that layout too (and only that
one conversion: the array is split into the named counters, then checked as they are).
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from common.frame_codec import BLOCK_FRAMES, unpack

ARRAYS = {"state_ids": np.int64, "next_ids": np.int64, "actions": np.int64, "rewards": np.float32,
          "terminals": np.bool_, "truncations": np.bool_, "origins": np.uint64}
LINKS = {"serials": np.int64, "next_slots": np.int64, "next_serials": np.int64}  # absent before n-step


COUNTER = "counters/"  # each counter's array is COUNTER + its name
POSITIONAL = ("next_frame_id", "size", "cursor", "added", "capacity", "frame_capacity", "history")
# ^ the order of the positional "counters" array of older snapshots: fixed, whatever the fields become


@dataclass(frozen=True)
class ReplayCounters:
    next_frame_id: int  # frames ever written; frame id i lives in ring slot i % frame_capacity
    size: int  # transitions held
    cursor: int  # the slot the next transition takes
    added: int  # transitions ever added
    capacity: int  # transitions the memory holds at most
    frame_capacity: int  # frames the ring holds
    history: int  # frames per stack

    def arrays(self) -> dict:
        """The snapshot's arrays of the counters: one int64 scalar each, by name."""
        return {COUNTER + k: np.array(getattr(self, k), np.int64) for k in COUNTERS}

    def to_array(self) -> np.ndarray:
        """The positional array older snapshots hold instead (what `of` still reads)."""
        return np.array([getattr(self, k) for k in POSITIONAL], np.int64)

    @classmethod
    def of(cls, snapshot: dict) -> "ReplayCounters":
        """The counters of a snapshot's arrays, named or (an older snapshot) positional;
        ValueError if one is missing, unknown, not one int64, or negative (capacity,
        frame_capacity or history: below 1)."""
        named = {k[len(COUNTER):]: v for k, v in snapshot.items() if isinstance(k, str) and k.startswith(COUNTER)}
        if "counters" in snapshot:
            if named:
                raise ValueError("both a positional counters array and named counters")
            named = _positional(snapshot["counters"])
        missing, unknown = sorted(set(COUNTERS) - set(named)), sorted(set(named) - set(COUNTERS))
        if missing or unknown:
            raise ValueError("; ".join(([f"counters missing: {', '.join(missing)}"] if missing else []) +
                                       ([f"unknown counters: {', '.join(unknown)}"] if unknown else [])))
        values = {}
        for k in COUNTERS:
            a = np.asarray(named[k])
            if a.dtype != np.int64 or a.shape != ():
                raise ValueError(f"counter {k} of shape {a.shape} {a.dtype}, not one int64")
            values[k] = int(a)
            if values[k] < (1 if k in ("capacity", "frame_capacity", "history") else 0):
                raise ValueError(f"counter {k} is {values[k]}")
        return cls(**values)


def _positional(counters) -> dict:
    """The one conversion of the older layout: its positional array, split into named counters."""
    c = np.asarray(counters)
    if c.dtype != np.int64 or c.shape != (len(POSITIONAL),):
        raise ValueError(f"counters of shape {c.shape} {c.dtype}, not ({len(POSITIONAL)},) int64")
    return dict(zip(POSITIONAL, c))


COUNTERS = tuple(f.name for f in fields(ReplayCounters))


PACKED = ("frame_codec", "frame_block_sizes", "frame_blocks", "frame_staging")


class Blocks(list):
    """A compressed memory's packed blocks (bytes), saved as one uint8 array "frame_blocks" by
    streaming each block to the file (common/checkpoint.save_arrays): no second copy of the
    frames is made, and copying a Blocks (for a background write) copies references only."""

    def copy(self) -> "Blocks":
        return Blocks(self)


def packed_blocks(snapshot: dict, frame_shape: tuple | None = None) -> tuple[str, list, np.ndarray]:
    """(codec, the packed blocks as bytes (None: never written), the staging block) of a
    compressed snapshot, its layout checked (ValueError otherwise) but not its blocks: each is
    checked where it is unpacked (check_blocks, snapshot_frames). frame_shape: the frames'
    (h, w) the reader expects (None: the snapshot's own)."""
    try:
        codec = bytes(np.asarray(snapshot["frame_codec"], np.uint8)).decode("ascii")
    except (UnicodeDecodeError, ValueError, TypeError):
        raise ValueError("a frame codec name that is not ASCII") from None
    if codec not in BLOCK_FRAMES:
        raise ValueError(f"unknown frame codec {codec!r}")
    c = ReplayCounters.of(snapshot)
    staging = np.asarray(snapshot["frame_staging"])
    k = staging.shape[0] if staging.ndim == 3 else 0
    want = staging.shape[1:] if frame_shape is None else tuple(frame_shape)
    if staging.dtype != np.uint8 or staging.shape[1:] != want or k < 1 or c.frame_capacity % k:
        raise ValueError(f"a staging block of shape {staging.shape} {staging.dtype}")
    sizes, data = np.asarray(snapshot["frame_block_sizes"]), snapshot["frame_blocks"]
    # a snapshot in memory holds its blocks; one read back from its file, their concatenation
    data = np.frombuffer(b"".join(data), np.uint8) if isinstance(data, Blocks) else np.asarray(data)
    if data.dtype != np.uint8 or data.ndim != 1:
        raise ValueError("packed frames that are not one uint8 array")
    used = -(-min(c.next_frame_id, c.frame_capacity) // k)
    if sizes.dtype != np.int64 or sizes.shape != (used,) or (sizes < 0).any() or int(sizes.sum()) != len(data):
        raise ValueError("block sizes that do not fit the packed frames")
    view, blocks, at = memoryview(np.ascontiguousarray(data)), [], 0
    for n in sizes.tolist():
        blocks.append(bytes(view[at:at + n]) if n else None)
        at += n
    return codec, blocks, staging


def check_blocks(codec: str, blocks: list, shape: tuple) -> None:
    """ValueError unless every written block unpacks to one block of `shape`."""
    for block in blocks:
        if block is not None:
            unpack(codec, block, shape)


def snapshot_frames(snapshot: dict, frame_shape: tuple | None = None) -> np.ndarray:
    """The snapshot's frame ring as one uint8 array (F, h, w), unpacked if it was saved packed."""
    if "frames" in snapshot:
        return np.asarray(snapshot["frames"])
    codec, blocks, staging = packed_blocks(snapshot, frame_shape)
    c, k = ReplayCounters.of(snapshot), staging.shape[0]
    used = min(c.next_frame_id, c.frame_capacity)
    out = np.zeros((len(blocks) * k, *staging.shape[1:]), np.uint8)
    for i, block in enumerate(blocks):
        if block is not None:
            out[i * k:(i + 1) * k] = unpack(codec, block, staging.shape)
    current, fill = (c.next_frame_id // k) % (c.frame_capacity // k), c.next_frame_id % k
    if fill:
        out[current * k:current * k + fill] = staging[:fill]
    return out[:used]
