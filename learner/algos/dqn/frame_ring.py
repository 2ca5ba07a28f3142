"""The replay memory's frame ring: every frame stored once, as uint8, in a ring addressed by an
absolute frame id that only grows (`next_frame_id`: the frames ever written); frame id i lives
in slot i % frame_capacity, and the ring holds the ids from `oldest` on. Stacks are read by
their frames' ids (`read`).

Here the ring is a numpy array on the host; learner/algos/dqn/device_replay.py keeps it on a
torch device and learner/algos/dqn/compressed_replay.py packed, behind the same five methods
(_alloc, _write, _read, array, _load).

It owns its part of a replay snapshot: the frames still in the ring (`snapshot`; streamed, a
raw ring on the host comes as a FrameSnapshot that keeps the ring as it is while it is written,
learner/algos/dqn/frame_snapshot.py), checked on the way back (`checked`, then `load`).
"""
from __future__ import annotations

import numpy as np

from common.replay_format import snapshot_frames
from learner.algos.dqn.frame_snapshot import FrameSnapshot


class FrameRing:
    STREAMS = True  # a numpy ring on the host: snapshot(streamed=True) streams it

    def __init__(self, frame_capacity: int, frame_shape: tuple):
        self.frame_capacity = frame_capacity
        self.frames = self._alloc((frame_capacity, *frame_shape))
        self.next_frame_id = 0
        self.streaming: list = []  # snapshots of the ring still being written (frame_snapshot.py)

    @property
    def oldest(self) -> int:
        """The oldest frame id the ring still holds (below 0 until it wrapped)."""
        return self.next_frame_id - self.frame_capacity

    @property
    def used(self) -> int:
        """Slots written so far."""
        return min(self.next_frame_id, self.frame_capacity)

    def add(self, frames: np.ndarray) -> np.ndarray:
        """Write frames into the ring; returns their absolute ids."""
        n = len(frames)
        ids = np.arange(self.next_frame_id, self.next_frame_id + n, dtype=np.int64)
        slots = ids % self.frame_capacity
        if self.streaming:
            self.streaming = [s for s in self.streaming if not s.closed]
            for s in self.streaming:
                s.before_write(slots)
        self._write(slots, frames)
        self.next_frame_id += n
        return ids

    def read(self, ids: np.ndarray):
        """The frames of ids (any shape of ids: stacks), a new array."""
        return self._read(ids % self.frame_capacity)

    def nbytes(self) -> int:
        """Memory the ring takes."""
        return self.frame_capacity * int(np.prod(self.frames.shape[1:]))

    # -- where the ring lives: here a numpy array --------------------------------------------
    def _alloc(self, shape: tuple):
        return np.zeros(shape, np.uint8)

    def _write(self, slots: np.ndarray, frames: np.ndarray) -> None:
        self.frames[slots] = frames

    def _read(self, slots: np.ndarray):
        """Stacks of the frames in slots (any shape of slots), a new array."""
        return self.frames[slots]

    def array(self, n: int) -> np.ndarray:
        """The ring's first n frames as a numpy array (a view where it can be)."""
        return self.frames[:n]

    def _load(self, frames: np.ndarray) -> None:
        self.frames[:len(frames)] = frames

    # -- snapshots ----------------------------------------------------------------------------
    def snapshot(self, streamed: bool = False) -> dict:
        """The snapshot's arrays of the frames still in the ring; streamed (a raw ring on the
        host only): a FrameSnapshot instead of a view."""
        if streamed and self.STREAMS:
            self.streaming.append(FrameSnapshot(self.frames, self.used))
            return {"frames": self.streaming[-1]}
        return self.snapshot_arrays(self.used)

    def snapshot_arrays(self, used: int) -> dict:
        """The snapshot's arrays of the ring's first `used` frames."""
        return {"frames": self.array(used)}

    def checked(self, snap: dict, used: int):
        """A snapshot's frames (`used` of them), checked, in the form `load` takes (ValueError)."""
        frames = snapshot_frames(snap, self.frames.shape[1:])
        if frames.dtype != np.uint8 or frames.shape != (used, *tuple(self.frames.shape[1:])):
            raise ValueError(f"frames of shape {frames.shape} {frames.dtype}")
        return frames

    def load(self, frames, next_frame_id: int) -> None:
        """Frames `checked` gave, with the frame count of their snapshot."""
        self._load(frames)
        self.next_frame_id = next_frame_id
