"""Which slots of the replay memory a batch takes: drawn uniformly from the transitions held, or
with `priorities` (learner/algos/dqn/priorities.py, `--dqn.prioritized`) in proportion to their
priorities. Either way only valid transitions (their frames all still in the frame ring) are
taken: an invalid draw is drawn again (and, by priority, never drawn again until its slot is
written anew), and after 8 rounds the batch is drawn from the valid ones alone.

It owns the random generator every draw uses (`rng`), whose state a checkpoint keeps so a
resumed learner draws what this one would have.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from learner.algos.dqn.priorities import Priorities


class Sampler:
    def __init__(self, seed: int = 0, priorities: Priorities | None = None):
        self.rng = np.random.default_rng(seed)
        self.priorities = priorities

    def indices(self, batch_size: int, size: int, valid: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
        """batch_size slots of the first `size`; valid: whether each slot of an array can be taken."""
        if size == 0:
            raise ValueError("cannot sample from an empty replay memory")
        if self.priorities is not None:
            return self._by_priority(batch_size, size, valid)
        idx = self.rng.integers(0, size, batch_size)
        for _ in range(8):  # rejection sampling; invalid transitions are rare
            bad = ~valid(idx)
            if not bad.any():
                return idx
            idx[bad] = self.rng.integers(0, size, int(bad.sum()))
        return self._any_valid(batch_size, size, valid)

    def _by_priority(self, batch_size: int, size: int, valid) -> np.ndarray:
        """Slots by priority; one whose frames are gone is never drawn again (its priority 0)
        until it is written anew, and the draw is made again for it."""
        pr = self.priorities
        idx = pr.sample(batch_size, self.rng)
        for _ in range(8):
            bad = (idx >= size) | ~valid(np.minimum(idx, size - 1))
            if not bad.any():
                return idx
            pr.drop(np.unique(idx[bad & (idx < size)]))
            if not pr.tree.total() > 0:
                break
            idx[bad] = pr.tree.sample(int(bad.sum()), self.rng)
        return self._any_valid(batch_size, size, valid)

    def _any_valid(self, batch_size: int, size: int, valid) -> np.ndarray:
        ok = np.flatnonzero(valid(np.arange(size)))
        if len(ok) == 0:
            raise ValueError("no valid transition in the replay memory")
        return self.rng.choice(ok, batch_size)
