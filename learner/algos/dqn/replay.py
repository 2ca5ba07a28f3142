"""DQN replay memory that stores every frame once, as uint8, and builds stacks when sampled.

It composes parts that each keep their own state: the frame ring (learner/algos/dqn/
frame_ring.py: every frame once, addressed by an absolute frame id), the transitions
(learner/algos/dqn/transitions.py: each the ids of its stacks' frames, its action, reward and
ending, its origin, and the links of its episode that n-step returns follow) and the draws
(learner/algos/dqn/sampling.py: uniform or by priority, and the random generator). The memory
builds batches from them (`sample`: stacks read from the ring, with `sample(..., n_step=n)`
n-step returns: "rewards" the discounted sums, "next_states" and "terminals" those of the last
step followed, "discounts" g^k for each), and snapshots them (`snapshot`, `restore`: checked
part by part before any part is loaded). The parts' state reads as the memory's own
(`next_frame_id`, `size`, `state_ids`, `rng`, ...).

With `priorities` (learner/algos/dqn/priorities.py, `--dqn.prioritized`) transitions are drawn
in proportion to their priorities instead of uniformly, and a batch carries the slots it drew
("indices") and their importance weights ("weights"); `update_priorities` takes the TD errors
of the update that used them.

Where the ring lives is the ring's: learner/algos/dqn/device_replay.py and compressed_replay.py
are this memory with another ring.
"""
from __future__ import annotations

import numpy as np

from common.replay_format import ARRAYS, LINKS, ReplayCounters
from learner.algos.dqn.frame_ring import FrameRing
from learner.algos.dqn.priorities import Priorities
from learner.algos.dqn.sampling import Sampler
from learner.algos.dqn.transitions import Transitions


class Forward:
    """An attribute of one of the memory's parts, read and written as the memory's own."""

    def __init__(self, part: str):
        self.part = part

    def __set_name__(self, owner, name: str) -> None:
        self.name = name

    def __get__(self, memory, owner=None):
        return self if memory is None else getattr(getattr(memory, self.part), self.name)

    def __set__(self, memory, value) -> None:
        setattr(getattr(memory, self.part), self.name, value)


class ReplayMemory:
    ARRAYS, LINKS = ARRAYS, LINKS  # the snapshot's format (common/replay_format.py)

    def __init__(self, capacity: int, history: int, frame_shape: tuple, frames_per_step: int,
                 seed: int = 0, frame_capacity: int | None = None, priorities: Priorities | None = None,
                 *, ring: FrameRing | None = None):
        """ring: where the frames live (a FrameRing of frame_capacity frames); None: a numpy
        ring on the host. Each transition adds frames_per_step frames and each episode
        `history` more; the default frame capacity's slack keeps the frames of the oldest
        transitions alive in the common case."""
        self.priorities = priorities
        if ring is None:
            ring = FrameRing(frame_capacity or self.default_frame_capacity(capacity, history, frames_per_step), frame_shape)
        self.ring = ring
        self.transitions = Transitions(capacity, history)
        self.sampler = Sampler(seed, priorities)

    @staticmethod
    def default_frame_capacity(capacity: int, history: int, frames_per_step: int) -> int:
        return capacity * frames_per_step * 5 // 4 + 64 * history

    # the parts' state, read and written as the memory's own
    frames = Forward("ring")
    frame_capacity = Forward("ring")
    next_frame_id = Forward("ring")
    capacity = Forward("transitions")
    history = Forward("transitions")
    size = Forward("transitions")
    cursor = Forward("transitions")
    added = Forward("transitions")
    state_ids = Forward("transitions")
    next_ids = Forward("transitions")
    actions = Forward("transitions")
    rewards = Forward("transitions")
    terminals = Forward("transitions")
    truncations = Forward("transitions")
    origins = Forward("transitions")
    serials = Forward("transitions")
    next_slots = Forward("transitions")
    next_serials = Forward("transitions")
    rng = Forward("sampler")

    def __len__(self) -> int:
        return self.transitions.size

    def add_frames(self, frames: np.ndarray) -> np.ndarray:
        """Write frames into the ring; returns their absolute ids."""
        return self.ring.add(frames)

    def add(self, state_ids, action: int, reward: float, terminal: bool, truncated: bool, next_ids,
            origin: tuple = (0, 0), priority: float | None = None) -> tuple:
        """Store one transition; returns its (slot, serial), for `link`. priority: its first
        priority, from its actor (prioritized replay only; None: the largest seen)."""
        slot, serial = self.transitions.add(state_ids, action, reward, terminal, truncated, next_ids, origin)
        if self.priorities is not None:
            self.priorities.added(slot, priority)
        return slot, serial

    def link(self, previous: tuple, following: tuple) -> None:
        """Record that transition `following` (slot, serial) comes right after `previous` in
        one episode, if `previous` is still in its slot."""
        self.transitions.link(previous, following)

    def _valid(self, idx: np.ndarray) -> np.ndarray:
        return self.transitions.valid(idx, self.ring.oldest)

    def frame_bytes(self) -> int:
        """Memory the frame ring takes."""
        return self.ring.nbytes()

    def valid_count(self) -> int:
        return int(self._valid(np.arange(self.size)).sum())

    def sample_indices(self, batch_size: int) -> np.ndarray:
        return self.sampler.indices(batch_size, self.size, self._valid)

    def gather(self, idx: np.ndarray, last: np.ndarray | None = None) -> dict:
        """The transitions idx; with `last` (n-step), the next states and terminals are those
        of the transitions last instead."""
        t, last = self.transitions, idx if last is None else last
        return {"states": self.ring.read(t.state_ids[idx]), "actions": t.actions[idx], "rewards": t.rewards[idx],
                "terminals": t.terminals[last], "next_states": self.ring.read(t.next_ids[last])}

    def sample(self, batch_size: int, n_step: int = 1, gamma: float = 0.99, beta: float = 1.0) -> dict:
        """A batch of transitions; with n_step > 1, of n-step returns (see the module's doc).
        Prioritized, also "indices" (the slots drawn, for update_priorities) and "weights"
        (importance weights with exponent beta)."""
        idx = self.sample_indices(batch_size)
        if n_step <= 1:
            batch = self.gather(idx)
        else:
            last, returns, discounts = self.follow(idx, n_step, gamma)
            batch = {**self.gather(idx, last), "rewards": returns, "discounts": discounts}
        if self.priorities is not None:
            batch["indices"], batch["weights"] = idx, self.priorities.weights(idx, self.size, beta)
        return batch

    def update_priorities(self, idx: np.ndarray, td_errors: np.ndarray) -> bool:
        """The TD errors of the update that used the slots idx become their priorities (False,
        and nothing changed, if they are not finite or do not fit: priorities.py)."""
        return self.priorities.update(idx, td_errors, self.size)

    def follow(self, idx: np.ndarray, n_step: int, gamma: float):
        """For each transition in idx, follow the links up to n_step - 1 times: returns the last
        transition reached, the discounted reward sum and gamma^(steps taken)."""
        return self.transitions.follow(idx, n_step, gamma, self.ring.oldest)

    # -- snapshots (--dqn.replay_snapshot) --------------------------------------------------
    def snapshot(self, streamed: bool = False) -> dict:
        """Plain numpy arrays of the whole memory (frames still in the ring only): views, to be
        copied to be kept. streamed: a raw frame ring on the host comes as a FrameSnapshot, kept
        as it is now while the ring is written (frame_snapshot.py), for checkpoint.save_arrays."""
        out = {**self.transitions.snapshot(), **self.ring.snapshot(streamed)}
        if self.priorities is not None:
            out.update(self.priorities.arrays(self.size))
        out.update(ReplayCounters(self.next_frame_id, self.size, self.cursor, self.added, self.capacity,
                                  self.frame_capacity, self.history).arrays())
        return out

    def restore(self, snap: dict) -> None:
        """Load a snapshot after checking that it fits this memory exactly and is internally
        consistent; raises ValueError (and leaves the memory untouched) otherwise."""
        try:
            c = ReplayCounters.of(snap)
            if (c.capacity, c.frame_capacity, c.history) != (self.capacity, self.frame_capacity, self.history):
                raise ValueError(f"it was taken of a memory of {c.capacity} transitions, {c.frame_capacity} frames and "
                                 f"history {c.history}; this one has {self.capacity}, {self.frame_capacity}, {self.history}")
            self.transitions.check_counters(c)
            frames = self.ring.checked(snap, min(c.next_frame_id, c.frame_capacity))
            arrays = self.transitions.checked(snap, c)
            ranked = checked_priorities(snap, c.size)
        except KeyError as e:
            raise ValueError(f"it lacks {e}") from None
        self.ring.load(frames, c.next_frame_id)
        self.transitions.load(arrays, c)
        if self.priorities is not None:
            self.priorities.restore(ranked, c.size)


def checked_priorities(snap: dict, size: int) -> dict:
    """A snapshot's priorities, if it has them and they fit (ValueError if they do not)."""
    if "priorities" not in snap:
        return {}
    p, top = np.asarray(snap["priorities"]), np.asarray(snap.get("priority_max", np.zeros(0)))
    if p.dtype != np.float64 or p.shape != (size,) or not np.isfinite(p).all() or (p < 0).any():
        raise ValueError(f"priorities of shape {p.shape} {p.dtype}, or not finite and >= 0")
    if top.dtype != np.float64 or top.shape != (1,) or not (np.isfinite(top).all() and top[0] > 0):
        raise ValueError("a largest priority that is not one finite number above 0")
    return {"priorities": p, "priority_max": top}
