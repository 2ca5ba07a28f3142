"""Prioritized replay's sum tree (Schaul et al. 2016), vectorized with numpy: a whole batch is
set or sampled with one numpy operation per level of the tree (20 levels for 10^6 slots),
never a Python loop over transitions.

The tree is one float64 array: node k's children are 2k and 2k+1, the root is node 1, and slot
i's priority is leaf `leaves + i`, where `leaves` is the power of two at or above the capacity.
Setting a batch of leaves recomputes each ancestor from its two children (not by adding a
difference), so rounding never accumulates however long a run is, and a slot set twice in one
batch is harmless: the last value given stands.
"""
from __future__ import annotations

import numpy as np


class SumTree:
    def __init__(self, capacity: int):
        if capacity < 1:
            raise ValueError("a sum tree needs at least one slot")
        self.capacity = capacity
        self.leaves = 1 << max(0, (capacity - 1).bit_length())
        self.depth = self.leaves.bit_length() - 1
        self.tree = np.zeros(2 * self.leaves, np.float64)

    def total(self) -> float:
        return float(self.tree[1])

    def get(self, slots: np.ndarray) -> np.ndarray:
        return self.tree[self.leaves + np.asarray(slots, np.int64)]

    def set(self, slots: np.ndarray, values: np.ndarray) -> None:
        """Set the leaves of `slots` (in range, values finite and >= 0: the caller checks)."""
        node = self.leaves + np.asarray(slots, np.int64)
        self.tree[node] = values
        for _ in range(self.depth):
            node = node >> 1
            self.tree[node] = self.tree[2 * node] + self.tree[2 * node + 1]

    def find(self, mass: np.ndarray) -> np.ndarray:
        """For each value in [0, total), the slot whose span of the cumulative sum holds it."""
        mass = np.array(mass, np.float64)
        node = np.ones(len(mass), np.int64)
        for _ in range(self.depth):
            left = self.tree[2 * node]
            right = mass >= left
            mass -= left * right
            node = 2 * node + right
        # rounding can carry a value at the very top past the last leaf with mass: clamp
        return np.minimum(node - self.leaves, self.capacity - 1)

    def sample(self, batch_size: int, rng: np.random.Generator) -> np.ndarray:
        """Slots drawn with probability priority / total, stratified (Schaul et al. 2016, B.2.1):
        one draw in each of batch_size equal parts of the total, which spreads a batch over the
        memory at no cost."""
        total = self.total()
        if not total > 0:
            raise ValueError("no transition has a priority above zero")
        mass = (np.arange(batch_size) + rng.random(batch_size)) * (total / batch_size)
        return self.find(np.minimum(mass, np.nextafter(total, 0)))
