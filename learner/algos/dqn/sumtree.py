"""Prioritized replay's sum tree (Schaul et al. 2016), vectorized with numpy: a whole batch is
set or drawn with a dozen numpy operations, never a Python loop over transitions.

What a batch costs in numpy is mostly its per-call overhead, so the tree is as shallow as it
can be: two levels. The slots are cut into blocks of BLOCK (64); each block keeps the sum of
its slots' priorities, and the running sum over the blocks is recomputed (one cumsum of
capacity / 64 values, 16,000 at 10^6) at the first draw after any change. A draw finds each
value's block with one searchsorted over that running sum, then its slot within the block with
one cumsum over the blocks reached, laid end to end, and one searchsorted more. BENCHMARKS.md
("Replay at scale") has it beside a tree of 32 children a node and cpprb's C++ one.

Sums are always recomputed from what they sum (a block's from its slots, the running sum from
the blocks'), never updated by adding a difference, so rounding never accumulates however long
a run is; and a slot set twice in one batch is harmless: the last value given stands.
"""
from __future__ import annotations

import numpy as np

BLOCK = 64


class SumTree:
    def __init__(self, capacity: int, block: int = BLOCK):
        if capacity < 1:
            raise ValueError("a sum tree needs at least one slot")
        self.capacity, self.block = capacity, block
        blocks = -(-capacity // block)
        self.leaves = np.zeros(blocks * block, np.float64)
        self.sums = np.zeros(blocks, np.float64)  # each block's slots, summed
        self._ends = None  # np.cumsum(self.sums), made when a draw needs it

    @property
    def nbytes(self) -> int:
        return self.leaves.nbytes + 2 * self.sums.nbytes

    def clear(self) -> None:
        self.leaves[:] = 0.0
        self.sums[:] = 0.0
        self._ends = None

    def ends(self) -> np.ndarray:
        if self._ends is None:
            self._ends = np.cumsum(self.sums)
        return self._ends

    def total(self) -> float:
        return float(self.ends()[-1])

    def get(self, slots: np.ndarray) -> np.ndarray:
        return self.leaves[np.asarray(slots, np.int64)]

    def set(self, slots: np.ndarray, values: np.ndarray) -> None:
        """Set the leaves of `slots` (in range, values finite and >= 0: the caller checks)."""
        slots = np.asarray(slots, np.int64)
        self.leaves[slots] = values
        blocks = slots // self.block
        if len(blocks) > 256:
            blocks = np.unique(blocks)
        self.sums[blocks] = self.leaves.reshape(-1, self.block)[blocks].sum(axis=1)
        self._ends = None

    def find(self, mass: np.ndarray) -> np.ndarray:
        """For each value in [0, total), the slot whose span of the cumulative sum holds it."""
        mass = np.array(mass, np.float64)
        ends, k = self.ends(), self.block
        block = np.minimum(np.searchsorted(ends, mass, side="right"), len(ends) - 1)
        mass -= ends[block] - self.sums[block]  # what lies before the block
        # within the blocks reached, laid end to end: one cumsum, one search
        rows = np.arange(len(mass)) * k
        within = np.cumsum(self.leaves.reshape(-1, k)[block])
        starts = np.concatenate(([0.0], within))
        slot = np.minimum(np.searchsorted(within, starts[rows] + mass, side="right") - rows, k - 1)
        # rounding can carry a value at the very top past the last slot with mass: clamp
        return np.minimum(block * k + slot, self.capacity - 1)

    def sample(self, batch_size: int, rng: np.random.Generator) -> np.ndarray:
        """Slots drawn with probability priority / total, stratified (Schaul et al. 2016, B.2.1):
        one draw in each of batch_size equal parts of the total, which spreads a batch over the
        memory at no cost."""
        total = self.total()
        if not total > 0:
            raise ValueError("no transition has a priority above zero")
        mass = (np.arange(batch_size) + rng.random(batch_size)) * (total / batch_size)
        return self.find(np.minimum(mass, np.nextafter(total, 0)))
