"""A3C: experience chunks become rollouts with their observation stacks rebuilt.

Each chunk is one rollout of `n_steps` agent steps. The stream's tail (kept by the gate between
chunks) is its newest `history` frames (the frames are sent once), so the state before every
step can be rebuilt and, unless the rollout ended in a terminal, the state after it (for the
bootstrap).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from learner.gate import Chunk
from protos.experience import ObsSpec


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


class RolloutAssembler:
    def __init__(self, spec: ObsSpec):
        self.spec = spec

    def add(self, chunk: Chunk) -> tuple:
        """(the rollout of one admitted chunk, the stream's new tail: its newest `history` frames)."""
        m, a = chunk.meta, chunk.arrays
        frames, tail = a["frames"], chunk.tail
        h, k = self.spec.history, self.spec.frames_per_step
        if tail is None:
            tail, frames = frames[:h], frames[h:]
        states, pos = [tail], 0
        for _ in range(m["n_steps"] - int(m["terminal"])):
            tail = np.concatenate([tail, frames[pos:pos + k]])[-h:]
            states.append(tail)
            pos += k
        return Rollout(m["actor_id"], np.stack(states), a["actions"].astype(np.int64), a["rewards"].copy(),
                       a["behaviour_logp"].copy(), a["lstm_h"].copy(), a["lstm_c"].copy(),
                       bool(m["terminal"]), bool(m["truncated"]), m["policy_version"]), tail.copy()


def host_batch(rollouts: list) -> dict:
    """A batch of rollouts as one host array per key, for one copy each to the learner's
    device: the states one after the other (sum of T + 1 or T, history, h, w), the LSTM states
    (B, size), the per-step arrays padded to the longest rollout (T, B), each rollout's length
    and terminal flag (B,), and `order`: the places of the real steps in the batch's (B, T)
    layout, rollout after rollout."""
    longest, n = max(len(r.actions) for r in rollouts), len(rollouts)
    rewards = np.zeros((longest, n), np.float32)
    actions = np.zeros((longest, n), np.int64)
    behaviour = np.zeros((longest, n), np.float32)
    for i, r in enumerate(rollouts):
        t = len(r.actions)
        rewards[:t, i], actions[:t, i], behaviour[:t, i] = r.rewards, r.actions, r.behaviour_logp
    return {"states": np.concatenate([r.states for r in rollouts]),
            "lstm_h": np.concatenate([r.lstm_h for r in rollouts]), "lstm_c": np.concatenate([r.lstm_c for r in rollouts]),
            "rewards": rewards, "actions": actions, "behaviour_logp": behaviour,
            "lengths": np.array([len(r.actions) for r in rollouts], np.int64),
            "terminal": np.array([r.terminal for r in rollouts], np.bool_),
            "order": np.concatenate([i * longest + np.arange(len(r.actions)) for i, r in enumerate(rollouts)])}
