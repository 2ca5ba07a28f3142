"""A snapshot of the replay's raw frame ring, streamed to its file while the loop goes on
writing the ring, with no copy of the ring made on the loop (issue: a replay of 10^6
transitions).

The snapshot is the ring as it was when it was taken. The writer thread takes it block by block
from its first slot (`blocks()`: a block is copied, then written, so it holds one block at a
time); before the loop writes frames into a block the writer has not taken yet, it copies that
block as it still is (`before_write`), and the writer takes the copy instead. So the blocks
copied are those the loop writes into while the writer is behind them: about the frames that
arrive during the write (a few hundred a second from a few actors, beside a writer that takes
tens of thousands), and, if the disk stalls, up to the whole ring. `copied` counts them. A
snapshot ends when the writer has taken every block or stops (`close`); the memory then
forgets it.

checkpoint.save_arrays writes it as one .npy member of the snapshot's shape and dtype (it reads
as an ordinary array); copy() is itself, since a background write hands it over as it is.
"""
from __future__ import annotations

import threading

import numpy as np

BLOCK_FRAMES = 1024  # frames a block: 4.7 MB of 60x80 frames


class FrameSnapshot:
    streamed = True  # checkpoint.save_arrays: write blocks(), not the object

    def __init__(self, frames: np.ndarray, used: int, block: int = BLOCK_FRAMES):
        self.frames, self.block = frames, block
        self.shape, self.dtype = (used, *frames.shape[1:]), frames.dtype
        self.n_blocks = -(-used // block)
        self._taken = np.zeros(self.n_blocks, np.bool_)  # handed to the writer
        self._copies: dict = {}  # block -> its frames as the snapshot has them, copied before a write
        self._lock = threading.Lock()
        self.closed = False
        self.copied = 0  # blocks copied for the loop's writes

    def copy(self) -> "FrameSnapshot":
        return self

    def before_write(self, slots: np.ndarray) -> None:
        """The loop is about to write the ring's `slots`: keep what the snapshot still needs."""
        if self.closed:
            return
        touched = np.unique(slots[slots < self.shape[0]] // self.block)
        if not len(touched):
            return
        with self._lock:
            if self.closed:
                return
            for b in touched.tolist():
                if not self._taken[b] and b not in self._copies:
                    self._copies[b] = self.frames[b * self.block:min((b + 1) * self.block, self.shape[0])].copy()
                    self.copied += 1

    def blocks(self):
        """The snapshot's frames, block after block (each an array the writer owns); once."""
        if self.closed:
            raise RuntimeError("this frame snapshot was already written or given up: take a new one")
        try:
            for b in range(self.n_blocks):
                with self._lock:
                    part = self._copies.pop(b, None)
                    if part is None:
                        part = self.frames[b * self.block:min((b + 1) * self.block, self.shape[0])].copy()
                    self._taken[b] = True
                yield part
        finally:
            self.close()

    def close(self) -> None:
        with self._lock:
            self.closed = True
            self._copies.clear()
