"""Prioritized replay's priorities (`--dqn.prioritized`; Schaul et al. 2016, proportional
variant): transition i is drawn with probability p_i^alpha / sum_k p_k^alpha, where p_i is
|TD error| + eps from the last update that used it, and a transition not yet used has the
largest p seen so far. Its loss is weighted by (N * P(i))^-beta, divided by the batch's largest
weight (as Dopamine does: no second tree for the smallest priority), with beta annealed from
`priority_beta` to 1 over the run by the trainer.

New transitions are noted and given their first priority together, before the next draw: one
sum-tree write per batch of arrivals, not one per transition. With Ape-X's actor priorities
(`--dqn.actor_priorities`) that first priority is the one the actor computed (a chunk's
`priorities` array, checked by the gate: finite, >= 0), plus eps, to the power alpha.

Priorities come from the learner's own updates, so a bad value is a bug or a diverged network,
never an attack; still, a TD error that is NaN or infinite would poison the tree (every draw
after it), so such a batch is refused as a whole, counted, and the tree keeps what it had.
"""
from __future__ import annotations

import logging

import numpy as np

from learner.algos.dqn.sumtree import SumTree

log = logging.getLogger("learner")


class Priorities:
    def __init__(self, capacity: int, alpha: float = 0.6, eps: float = 1e-6):
        self.alpha, self.eps = alpha, eps
        self.tree = SumTree(capacity)
        self.max_priority = 1.0  # the largest p seen (before the exponent alpha)
        self._fresh: list = []
        self._given: list = []  # the first priority of each fresh slot; nan: the largest seen
        self.refused = 0  # batches of priorities refused (not finite, negative, wrong length)
        self.from_actors = 0  # transitions that came with their actor's priority

    def added(self, slot: int, priority: float | None = None) -> None:
        self._fresh.append(slot)
        self._given.append(np.nan if priority is None else priority)
        self.from_actors += priority is not None

    def flush(self) -> None:
        """Give the transitions added since the last draw their first priority: their actor's,
        or the largest priority seen."""
        if self._fresh:
            slots = np.fromiter(self._fresh, np.int64, len(self._fresh))
            given = np.fromiter(self._given, np.float64, len(self._given))
            self._fresh, self._given = [], []
            first = np.where(np.isnan(given), self.max_priority, given + self.eps)
            self.tree.set(slots, first ** self.alpha)

    def sample(self, batch_size: int, rng: np.random.Generator) -> np.ndarray:
        self.flush()
        return self.tree.sample(batch_size, rng)

    def drop(self, slots: np.ndarray) -> None:
        """Never draw these again until they are written anew (their frames are gone)."""
        self.tree.set(slots, np.zeros(len(slots)))

    def weights(self, slots: np.ndarray, size: int, beta: float) -> np.ndarray:
        """Importance weights of drawn slots, the batch's largest 1."""
        p = self.tree.get(slots) / self.tree.total()
        w = (size * np.maximum(p, 1e-12)) ** -beta
        return (w / w.max()).astype(np.float32)

    def check(self, slots: np.ndarray, values: np.ndarray, size: int) -> str | None:
        """Why a batch of priorities cannot be taken (None: it can)."""
        slots, values = np.asarray(slots), np.asarray(values)
        if slots.ndim != 1 or values.shape != slots.shape:
            return f"{values.shape} priorities for {slots.shape} transitions"
        if not np.issubdtype(values.dtype, np.floating) and not np.issubdtype(values.dtype, np.integer):
            return f"priorities of dtype {values.dtype}"
        if not np.isfinite(values).all():
            return "a priority that is NaN or infinite"
        if (values < 0).any():
            return "a negative priority"
        if len(slots) and (slots.min() < 0 or slots.max() >= size):
            return "a transition outside the memory"
        return None

    def update(self, slots: np.ndarray, td_errors: np.ndarray, size: int) -> bool:
        """New priorities |td_error| + eps for the slots a batch drew; False (and nothing
        changed) if they cannot be taken."""
        td = np.abs(np.asarray(td_errors, np.float64))
        why = self.check(slots, td, size)
        if why is not None:
            self.refused += 1
            log.warning("priorities refused: %s; the sum tree keeps the ones it had", why)
            return False
        self.flush()  # a fresh slot drawn and updated keeps the update, not a later first priority
        p = td + self.eps
        self.max_priority = max(self.max_priority, float(p.max(initial=0.0)))
        self.tree.set(slots, p ** self.alpha)
        return True

    # -- snapshots ----------------------------------------------------------------------------
    def arrays(self, size: int) -> dict:
        self.flush()
        return {"priorities": self.tree.get(np.arange(size)), "priority_max": np.array([self.max_priority])}

    def restore(self, arrays: dict, size: int) -> None:
        """From a snapshot's arrays (checked by the caller); without them (a snapshot taken
        without --dqn.prioritized) every transition starts at priority 1."""
        self._fresh, self._given = [], []
        self.tree.clear()
        if "priorities" in arrays:
            self.max_priority = float(arrays["priority_max"][0])
            self.tree.set(np.arange(size), arrays["priorities"])
        else:
            self.max_priority = 1.0
            self.tree.set(np.arange(size), np.ones(size))
