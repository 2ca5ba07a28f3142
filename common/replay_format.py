"""The replay snapshot's format: the arrays a DQN replay memory is saved as beside a checkpoint
(`--dqn.replay_snapshot`), read back by the memory itself (learner/algos/dqn/replay.py), the
run state, and the audit (common/audit.py), each by name.

    counters      int64 (7,)     ReplayCounters, in COUNTERS' order
    frames        uint8 (F, h, w) the frames still in the ring, F = min(next_frame_id, frame_capacity)
    state_ids, next_ids   int64 (size, history)  frame ids of each transition's stacks
    actions int64, rewards float32, terminals bool, truncations bool   (size,)
    origins       uint64 (size, 2)  (episode_id, step) each transition came from
    serials, next_slots, next_serials   int64 (size,)  the links of n-step returns (optional)
"""
from __future__ import annotations

from dataclasses import astuple, dataclass, fields

import numpy as np

ARRAYS = {"state_ids": np.int64, "next_ids": np.int64, "actions": np.int64, "rewards": np.float32,
          "terminals": np.bool_, "truncations": np.bool_, "origins": np.uint64}
LINKS = {"serials": np.int64, "next_slots": np.int64, "next_serials": np.int64}  # absent before n-step


@dataclass(frozen=True)
class ReplayCounters:
    next_frame_id: int  # frames ever written; frame id i lives in ring slot i % frame_capacity
    size: int  # transitions held
    cursor: int  # the slot the next transition takes
    added: int  # transitions ever added
    capacity: int  # transitions the memory holds at most
    frame_capacity: int  # frames the ring holds
    history: int  # frames per stack

    def to_array(self) -> np.ndarray:
        return np.array(astuple(self), np.int64)

    @classmethod
    def of(cls, snapshot: dict) -> "ReplayCounters":
        """The counters of a snapshot's arrays (ValueError if they are not a counters array)."""
        c = np.asarray(snapshot["counters"])
        if c.dtype != np.int64 or c.shape != (len(COUNTERS),):
            raise ValueError(f"counters of shape {c.shape} {c.dtype}, not ({len(COUNTERS)},) int64")
        return cls(*(int(x) for x in c))


COUNTERS = tuple(f.name for f in fields(ReplayCounters))
