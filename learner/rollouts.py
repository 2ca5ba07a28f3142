"""A3C: experience chunks become rollouts with their observation stacks rebuilt.

Each chunk is one rollout of `n_steps` agent steps. The learner keeps each actor's newest
`history` frames between chunks (the frames are sent once), so it can rebuild the state before
every step and, unless the rollout ended in a terminal, the state after it (for the bootstrap).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from learner.streams import EpisodeStreams
from protos import Message, ProtocolError
from protos.experience import ObsSpec, check_experience


@dataclass
class Rollout:
    actor_id: str
    states: np.ndarray  # (T + 1, history, h, w) uint8; the last is the state after the rollout (T only at a terminal)
    actions: np.ndarray  # (T,)
    rewards: np.ndarray  # (T,)
    behaviour_logp: np.ndarray  # (T,)
    lstm_h: np.ndarray  # (1, size), the state before the first step
    lstm_c: np.ndarray
    terminal: bool
    truncated: bool
    policy_version: int


class RolloutAssembler(EpisodeStreams):
    def __init__(self, spec: ObsSpec, max_open: int = 4096):
        super().__init__(max_open)
        self.spec = spec

    def add(self, msg: Message) -> Rollout:
        check_experience(msg, self.spec)
        a = msg.arrays
        for name in ("behaviour_logp", "lstm_h", "lstm_c"):
            if name not in a:
                raise ProtocolError("missing_array", f"{name} is required for A3C rollouts")
        tail, step = self.continuing(msg)
        m, frames = msg.meta, a["frames"]
        h, k = self.spec.history, self.spec.frames_per_step
        if tail is None:
            tail, frames = frames[:h], frames[h:]
        states, pos = [tail], 0
        for _ in range(m["n_steps"] - int(m["terminal"])):
            tail = np.concatenate([tail, frames[pos:pos + k]])[-h:]
            states.append(tail)
            pos += k
        self.advance(msg, tail.copy(), step)
        return Rollout(m["actor_id"], np.stack(states), a["actions"].astype(np.int64), a["rewards"].copy(),
                       a["behaviour_logp"].copy(), a["lstm_h"].copy(), a["lstm_c"].copy(),
                       bool(m["terminal"]), bool(m["truncated"]), m["policy_version"])
