"""DQN replay memory that stores every frame once, as uint8, and builds stacks when sampled.

Frames live in a ring addressed by an absolute frame id that only grows; a transition records
the ids of its state's and its next state's frames. A transition is valid while all its frames
are still in the ring, so no sampled stack can straddle the write cursor; stacks never straddle
an episode start because an episode's first state is its own first `history` frames. Terminal
and truncated are kept apart: only a terminal stops the bootstrap.

Transitions of one episode are linked in order (`link`), each to the one after it, so that
`sample(..., n_step=n)` can build n-step returns at sampling time while the memory keeps the
one-step transitions the actors sent: r_t + g r_t+1 + ... + g^(k-1) r_t+k-1, bootstrapped from
the k-th next state with discount g^k, where k <= n stops early at the episode's end or where a
later transition was overwritten. A link names its successor's serial number (its place in
the order of insertion), so a slot that was since reused is never followed.

Each transition also keeps its origin, (episode id, step in that episode's stream), so that a
snapshot can be checked transition by transition against what the actors sent
(common/audit.py).

With `priorities` (learner/algos/dqn/priorities.py, `--dqn.prioritized`) transitions are drawn
in proportion to their priorities instead of uniformly, and a batch carries the slots it drew
("indices") and their importance weights ("weights"); `update_priorities` takes the TD errors
of the update that used them.
"""
from __future__ import annotations

import numpy as np

from common.replay_format import ARRAYS, LINKS, ReplayCounters, snapshot_frames
from learner.algos.dqn.frame_snapshot import FrameSnapshot
from learner.algos.dqn.priorities import Priorities


class ReplayMemory:
    def __init__(self, capacity: int, history: int, frame_shape: tuple, frames_per_step: int,
                 seed: int = 0, frame_capacity: int | None = None, priorities: Priorities | None = None):
        self.capacity, self.history = capacity, history
        self.priorities = priorities
        # Each transition adds frames_per_step frames and each episode `history` more; the slack
        # keeps the frames of the oldest transitions alive in the common case.
        self.frame_capacity = frame_capacity or self.default_frame_capacity(capacity, history, frames_per_step)
        self.frames = self._alloc_frames((self.frame_capacity, *frame_shape))
        self.next_frame_id = 0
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
        self.rng = np.random.default_rng(seed)
        self._streaming: list = []  # snapshots of the frame ring still being written (frame_snapshot.py)

    @staticmethod
    def default_frame_capacity(capacity: int, history: int, frames_per_step: int) -> int:
        return capacity * frames_per_step * 5 // 4 + 64 * history

    def __len__(self) -> int:
        return self.size

    def add_frames(self, frames: np.ndarray) -> np.ndarray:
        """Write frames into the ring; returns their absolute ids."""
        n = len(frames)
        ids = np.arange(self.next_frame_id, self.next_frame_id + n, dtype=np.int64)
        slots = ids % self.frame_capacity
        if self._streaming:
            self._streaming = [s for s in self._streaming if not s.closed]
            for s in self._streaming:
                s.before_write(slots)
        self._write_frames(slots, frames)
        self.next_frame_id += n
        return ids

    # -- where the frame ring lives: here a numpy array; learner/algos/dqn/device_replay.py keeps
    # it on a torch device behind the same five methods
    def _alloc_frames(self, shape: tuple):
        return np.zeros(shape, np.uint8)

    def _write_frames(self, slots: np.ndarray, frames: np.ndarray) -> None:
        self.frames[slots] = frames

    def _read_frames(self, slots: np.ndarray):
        """Stacks of the frames in slots (any shape of slots), a new array."""
        return self.frames[slots]

    def _frames_array(self, n: int) -> np.ndarray:
        """The ring's first n frames as a numpy array (a view where it can be)."""
        return self.frames[:n]

    def _load_frames(self, frames: np.ndarray) -> None:
        self.frames[:len(frames)] = frames

    def add(self, state_ids, action: int, reward: float, terminal: bool, truncated: bool, next_ids,
            origin: tuple = (0, 0), priority: float | None = None) -> tuple:
        """Store one transition; returns its (slot, serial), for `link`. priority: its first
        priority, from its actor (prioritized replay only; None: the largest seen)."""
        i = self.cursor
        self.origins[i] = origin
        self.serials[i] = self.added
        self.next_slots[i] = self.next_serials[i] = -1
        self.state_ids[i] = state_ids
        self.next_ids[i] = next_ids
        self.actions[i], self.rewards[i] = action, reward
        self.terminals[i], self.truncations[i] = terminal, truncated
        if self.priorities is not None:
            self.priorities.added(i, priority)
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

    def _valid(self, idx: np.ndarray) -> np.ndarray:
        oldest = self.next_frame_id - self.frame_capacity
        return (self.state_ids[idx, 0] >= oldest) & (self.next_ids[idx, 0] >= oldest)

    def frame_bytes(self) -> int:
        """Memory the frame ring takes."""
        return self.frame_capacity * int(np.prod(self.frames.shape[1:]))

    def valid_count(self) -> int:
        return int(self._valid(np.arange(self.size)).sum())

    def sample_indices(self, batch_size: int) -> np.ndarray:
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay memory")
        if self.priorities is not None:
            return self._draw_prioritized(batch_size)
        idx = self.rng.integers(0, self.size, batch_size)
        for _ in range(8):  # rejection sampling; invalid transitions are rare
            bad = ~self._valid(idx)
            if not bad.any():
                return idx
            idx[bad] = self.rng.integers(0, self.size, int(bad.sum()))
        return self._any_valid(batch_size)

    def _draw_prioritized(self, batch_size: int) -> np.ndarray:
        """Slots by priority; one whose frames are gone is never drawn again (its priority 0)
        until it is written anew, and the draw is made again for it."""
        pr = self.priorities
        idx = pr.sample(batch_size, self.rng)
        for _ in range(8):
            bad = (idx >= self.size) | ~self._valid(np.minimum(idx, self.size - 1))
            if not bad.any():
                return idx
            pr.drop(np.unique(idx[bad & (idx < self.size)]))
            if not pr.tree.total() > 0:
                break
            idx[bad] = pr.tree.sample(int(bad.sum()), self.rng)
        return self._any_valid(batch_size)

    def _any_valid(self, batch_size: int) -> np.ndarray:
        valid = np.flatnonzero(self._valid(np.arange(self.size)))
        if len(valid) == 0:
            raise ValueError("no valid transition in the replay memory")
        return self.rng.choice(valid, batch_size)

    def gather(self, idx: np.ndarray, last: np.ndarray | None = None) -> dict:
        """The transitions idx; with `last` (n-step), the next states and terminals are those
        of the transitions last instead."""
        f = self.frame_capacity
        last = idx if last is None else last
        return {
            "states": self._read_frames(self.state_ids[idx] % f),
            "actions": self.actions[idx],
            "rewards": self.rewards[idx],
            "terminals": self.terminals[last],
            "next_states": self._read_frames(self.next_ids[last] % f),
        }

    def sample(self, batch_size: int, n_step: int = 1, gamma: float = 0.99, beta: float = 1.0) -> dict:
        """A batch of transitions; with n_step > 1, of n-step returns (see the module's doc):
        "rewards" are then the discounted sums, "next_states" and "terminals" those of the last
        step followed, and "discounts" g^k for each. Prioritized, also "indices" (the slots
        drawn, for update_priorities) and "weights" (importance weights with exponent beta)."""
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
        last = idx.copy()
        returns = self.rewards[idx].astype(np.float32)
        discounts = np.full(len(idx), gamma, np.float32)
        ended = self.terminals[idx] | self.truncations[idx]
        for _ in range(n_step - 1):
            nxt = self.next_slots[last]
            go = ~ended & (nxt >= 0)
            go[go] = self.serials[nxt[go]] == self.next_serials[last[go]]
            go[go] = self._valid(nxt[go])
            if not go.any():
                break
            j = nxt[go]
            returns[go] += discounts[go] * self.rewards[j]
            discounts[go] *= gamma
            last[go] = j
            ended[go] = self.terminals[j] | self.truncations[j]
        return last, returns, discounts

    # -- snapshots (--dqn.replay_snapshot) --------------------------------------------------
    ARRAYS, LINKS = ARRAYS, LINKS  # the snapshot's format (common/replay_format.py)
    STREAMS_FRAMES = True  # a numpy ring on the host: snapshot(streamed=True) streams it

    def snapshot(self, streamed: bool = False) -> dict:
        """Plain numpy arrays of the whole memory (frames still in the ring only): views, to be
        copied to be kept. streamed: a raw frame ring on the host comes as a FrameSnapshot, kept
        as it is now while the ring is written (frame_snapshot.py), for checkpoint.save_arrays."""
        used = min(self.next_frame_id, self.frame_capacity)
        out = {k: getattr(self, k)[:self.size] for k in {**self.ARRAYS, **self.LINKS}}
        if streamed and self.STREAMS_FRAMES:
            self._streaming.append(FrameSnapshot(self.frames, used))
            out["frames"] = self._streaming[-1]
        else:
            out.update(self._frame_arrays(used))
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
            next_frame_id, size, cursor, added = c.next_frame_id, c.size, c.cursor, c.added
            capacity, frame_capacity, history = c.capacity, c.frame_capacity, c.history
            if (capacity, frame_capacity, history) != (self.capacity, self.frame_capacity, self.history):
                raise ValueError(f"it was taken of a memory of {capacity} transitions, {frame_capacity} frames and "
                                 f"history {history}; this one has {self.capacity}, {self.frame_capacity}, {self.history}")
            if not (0 <= size <= capacity and 0 <= cursor < capacity and added >= size and next_frame_id >= 0):
                raise ValueError("inconsistent counters")
            if size < capacity and cursor != size % capacity:
                raise ValueError("inconsistent counters")
            frames = self._snapshot_frames(snap, min(next_frame_id, frame_capacity))
            arrays = {}
            for k, dtype in self.ARRAYS.items():
                a = np.asarray(snap[k])
                if k == "origins" and a.dtype == np.int64 and (a >= 0).all():
                    a = a.astype(np.uint64)  # snapshots before protocol 3 kept them signed
                want = (size, history) if k.endswith("_ids") else (size, 2) if k == "origins" else (size,)
                if a.dtype != dtype or a.shape != want:
                    raise ValueError(f"{k} of shape {a.shape} {a.dtype}")
                arrays[k] = a
            for k in ("state_ids", "next_ids"):
                if size and (arrays[k].min() < 0 or arrays[k].max() >= next_frame_id):
                    raise ValueError(f"{k} outside the frames written")
            links = {k: np.asarray(snap[k]) for k in self.LINKS if k in snap}
            if links:  # a snapshot without links restores without them: n-step starts afresh
                if set(links) != set(self.LINKS) or any(a.dtype != np.int64 or a.shape != (size,) for a in links.values()):
                    raise ValueError("the transition links do not fit")
                if size and (links["next_slots"].min() < -1 or links["next_slots"].max() >= size):
                    raise ValueError("a transition link outside the memory")
            else:
                links = {k: np.full(size, -1, np.int64) for k in self.LINKS}
            arrays.update(links)
            ranked = self._check_priorities(snap, size)
        except KeyError as e:
            raise ValueError(f"it lacks {e}") from None
        self._load_frames(frames)
        for k, a in arrays.items():
            getattr(self, k)[:size] = a
        self.next_frame_id, self.size, self.cursor, self.added = next_frame_id, size, cursor, added
        if self.priorities is not None:
            self.priorities.restore(ranked, size)

    def _frame_arrays(self, used: int) -> dict:
        """The snapshot's arrays of the frame ring's first `used` frames."""
        return {"frames": self._frames_array(used)}

    def _snapshot_frames(self, snap: dict, used: int):
        """The snapshot's frames, checked, in the form _load_frames takes (ValueError)."""
        frames = snapshot_frames(snap, self.frames.shape[1:])
        if frames.dtype != np.uint8 or frames.shape != (used, *tuple(self.frames.shape[1:])):
            raise ValueError(f"frames of shape {frames.shape} {frames.dtype}")
        return frames

    @staticmethod
    def _check_priorities(snap: dict, size: int) -> dict:
        """A snapshot's priorities, if it has them and they fit (ValueError if they do not)."""
        if "priorities" not in snap:
            return {}
        p, top = np.asarray(snap["priorities"]), np.asarray(snap.get("priority_max", np.zeros(0)))
        if p.dtype != np.float64 or p.shape != (size,) or not np.isfinite(p).all() or (p < 0).any():
            raise ValueError(f"priorities of shape {p.shape} {p.dtype}, or not finite and >= 0")
        if top.dtype != np.float64 or top.shape != (1,) or not (np.isfinite(top).all() and top[0] > 0):
            raise ValueError("a largest priority that is not one finite number above 0")
        return {"priorities": p, "priority_max": top}
