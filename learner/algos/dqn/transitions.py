"""The replay memory's transitions, in slots of a ring of `capacity`: each records the ids of its
state's and its next state's frames in the frame ring (learner/algos/dqn/frame_ring.py), its
action and reward, and whether it ended its episode. Terminal and truncated are kept apart:
only a terminal stops the bootstrap. A transition is valid while all its frames are still in
the ring (`valid`), so no sampled stack can straddle the ring's write cursor; stacks never
straddle an episode start because an episode's first state is its own first `history` frames.

Transitions of one episode are linked in order (`link`), each to the one after it, so that
n-step returns are built at sampling time (`follow`) while the memory keeps the one-step
transitions the actors sent: r_t + g r_t+1 + ... + g^(k-1) r_t+k-1, bootstrapped from the k-th
next state with discount g^k, where k <= n stops early at the episode's end or where a later
transition was overwritten. A link names its successor's serial number (its place in the order
of insertion, `added` when it was written), so a slot that was since reused is never followed.

Each transition also keeps its origin, (episode id, step in that episode's stream), so that a
snapshot can be checked transition by transition against what the actors sent
(common/audit.py).

It owns its part of a replay snapshot: the arrays of common/replay_format.py's ARRAYS and
LINKS, checked on the way back (`checked`, then `load`).
"""
from __future__ import annotations

import numpy as np

from common.replay_format import ARRAYS, LINKS, ReplayCounters


class Transitions:
    def __init__(self, capacity: int, history: int):
        self.capacity, self.history = capacity, history
        self.state_ids = np.zeros((capacity, history), np.int64)
        self.next_ids = np.zeros((capacity, history), np.int64)
        self.actions = np.zeros(capacity, np.int64)
        self.rewards = np.zeros(capacity, np.float32)
        self.terminals = np.zeros(capacity, np.bool_)
        self.truncations = np.zeros(capacity, np.bool_)
        self.origins = np.zeros((capacity, 2), np.uint64)  # (episode id, step): ids are any uint64
        self.serials = np.zeros(capacity, np.int64)  # the value of `added` when the slot was written
        self.next_slots = np.full(capacity, -1, np.int64)  # the episode's next transition, -1: none yet
        self.next_serials = np.full(capacity, -1, np.int64)  # ... and the serial it had
        self.size = self.cursor = 0
        self.added = 0  # transitions ever added

    def add(self, state_ids, action: int, reward: float, terminal: bool, truncated: bool, next_ids,
            origin: tuple = (0, 0)) -> tuple:
        """Store one transition at the cursor; returns its (slot, serial), for `link`."""
        i = self.cursor
        self.origins[i] = origin
        self.serials[i] = self.added
        self.next_slots[i] = self.next_serials[i] = -1
        self.state_ids[i] = state_ids
        self.next_ids[i] = next_ids
        self.actions[i], self.rewards[i] = action, reward
        self.terminals[i], self.truncations[i] = terminal, truncated
        self.cursor = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)
        self.added += 1
        return i, self.added - 1

    def link(self, previous: tuple, following: tuple) -> None:
        """Record that transition `following` (slot, serial) comes right after `previous` in
        one episode, if `previous` is still in its slot."""
        slot, serial = previous
        if self.serials[slot] == serial:
            self.next_slots[slot], self.next_serials[slot] = following

    def valid(self, idx: np.ndarray, oldest: int) -> np.ndarray:
        """Whether each transition of idx has its frames from frame id `oldest` on."""
        return (self.state_ids[idx, 0] >= oldest) & (self.next_ids[idx, 0] >= oldest)

    def follow(self, idx: np.ndarray, n_step: int, gamma: float, oldest: int):
        """For each transition in idx, follow the links up to n_step - 1 times, never to one
        whose frames are gone (before `oldest`): returns the last transition reached, the
        discounted reward sum and gamma^(steps taken)."""
        last = idx.copy()
        returns = self.rewards[idx].astype(np.float32)
        discounts = np.full(len(idx), gamma, np.float32)
        ended = self.terminals[idx] | self.truncations[idx]
        for _ in range(n_step - 1):
            nxt = self.next_slots[last]
            go = ~ended & (nxt >= 0)
            go[go] = self.serials[nxt[go]] == self.next_serials[last[go]]
            go[go] = self.valid(nxt[go], oldest)
            if not go.any():
                break
            j = nxt[go]
            returns[go] += discounts[go] * self.rewards[j]
            discounts[go] *= gamma
            last[go] = j
            ended[go] = self.terminals[j] | self.truncations[j]
        return last, returns, discounts

    # -- snapshots ----------------------------------------------------------------------------
    def snapshot(self) -> dict:
        """The arrays of the transitions held: views, to be copied to be kept."""
        return {k: getattr(self, k)[:self.size] for k in {**ARRAYS, **LINKS}}

    def check_counters(self, c: ReplayCounters) -> None:
        """ValueError unless a snapshot's counters of transitions agree with one another."""
        size, cursor, capacity = c.size, c.cursor, c.capacity
        if not (0 <= size <= capacity and 0 <= cursor < capacity and c.added >= size and c.next_frame_id >= 0):
            raise ValueError("inconsistent counters")
        if size < capacity and cursor != size % capacity:
            raise ValueError("inconsistent counters")

    def checked(self, snap: dict, c: ReplayCounters) -> dict:
        """A snapshot's transition arrays, checked against its counters (ValueError; KeyError
        for one that is missing); without links, links to nothing (n-step starts afresh)."""
        size, history = c.size, c.history
        arrays = {}
        for k, dtype in ARRAYS.items():
            a = np.asarray(snap[k])
            if k == "origins" and a.dtype == np.int64 and (a >= 0).all():
                a = a.astype(np.uint64)  # snapshots before protocol 3 kept them signed
            want = (size, history) if k.endswith("_ids") else (size, 2) if k == "origins" else (size,)
            if a.dtype != dtype or a.shape != want:
                raise ValueError(f"{k} of shape {a.shape} {a.dtype}")
            arrays[k] = a
        for k in ("state_ids", "next_ids"):
            if size and (arrays[k].min() < 0 or arrays[k].max() >= c.next_frame_id):
                raise ValueError(f"{k} outside the frames written")
        links = {k: np.asarray(snap[k]) for k in LINKS if k in snap}
        if links:  # a snapshot without links restores without them: n-step starts afresh
            if set(links) != set(LINKS) or any(a.dtype != np.int64 or a.shape != (size,) for a in links.values()):
                raise ValueError("the transition links do not fit")
            if size and (links["next_slots"].min() < -1 or links["next_slots"].max() >= size):
                raise ValueError("a transition link outside the memory")
        else:
            links = {k: np.full(size, -1, np.int64) for k in LINKS}
        return {**arrays, **links}

    def load(self, arrays: dict, c: ReplayCounters) -> None:
        """Arrays `checked` gave, with the counters of their snapshot."""
        for k, a in arrays.items():
            getattr(self, k)[:c.size] = a
        self.size, self.cursor, self.added = c.size, c.cursor, c.added
