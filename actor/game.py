"""One of an actor's games (actor/worker.py plays several side by side): its engine, its
running episode, and the chunk of experience being filled for the learner."""
from __future__ import annotations

import os

import numpy as np

from actor.env import DoomEnv


def one_step_priorities(q_taken, q_max, rewards, terminal: bool, bootstrap: float, gamma: float) -> np.ndarray:
    """Ape-X's first priorities of a chunk's steps (settings.arrays lists "priorities"): each
    step's one-step TD error under the actor's own network, |r_t + gamma max_a Q(s_t+1, a) -
    Q(s_t, a_t)|. q_taken[t] = Q(s_t, a_t) and q_max[t] = max_a Q(s_t, a) come from the forward
    pass that chose a_t; the last step's next state is valued by `bootstrap` (max_a Q of the
    state after the chunk), or by nothing when the chunk ends at a terminal state."""
    q_taken, q_max = np.asarray(q_taken, np.float64), np.asarray(q_max, np.float64)
    following = np.append(q_max[1:], 0.0 if terminal else bootstrap)
    td = np.asarray(rewards, np.float64) + gamma * following - q_taken
    return np.abs(td).astype(np.float32)


def game_seed(seed: int, game: int) -> int:
    """The seed of an actor's game `game` (game 0 plays with the actor's own seed)."""
    return seed + 1_000_003 * game


class Game:
    """One of an actor's games and its running episode: the chunk being filled, and what the
    next chunk's header needs."""

    def __init__(self, index: int, env: DoomEnv, engines: list):
        self.index, self.env = index, env
        self.engines = engines  # pids of this game's engine: what the watchdog kills if it hangs
        self.audit = None  # common.audit.AuditLog of this game's episodes, with --audit-dir
        self.episode_id = None  # None: the next decision begins a new episode

    def begin(self, first_frames: np.ndarray, lstm) -> None:
        self.episode_id = int.from_bytes(os.urandom(8), "little")  # any uint64
        self.seq, self.score, self.steps, self.played = 0, 0.0, 0, 0
        self._empty_chunk([first_frames], lstm)
        if self.audit is not None:
            self.audit.discard()  # records of an abandoned episode's unsent chunk

    def next_chunk(self, lstm) -> None:
        """The chunk was sent: the next one starts empty, from the recurrent state now."""
        self.seq += 1
        self._empty_chunk([], lstm)

    def _empty_chunk(self, frames: list, lstm) -> None:
        self.frames, self.actions, self.rewards, self.raw, self.logps = frames, [], [], [], []
        self.q_taken, self.q_max = [], []  # Q(s, a) and max Q(s) of each step (actor priorities)
        self.priorities = None  # the chunk's, made when it is sent
        self.lstm = lstm  # the recurrent state before the chunk's first step

    def chunk_arrays(self, names: tuple, frame_shape: tuple) -> dict:
        """The chunk's arrays of these names (settings.arrays) for the wire."""
        made = {
            "frames": lambda: np.concatenate(self.frames) if self.frames else np.zeros((0, *frame_shape), np.uint8),
            "actions": lambda: np.asarray(self.actions, np.int32),
            "rewards": lambda: np.asarray(self.rewards, np.float32),
            "raw_rewards": lambda: np.asarray(self.raw, np.float32),
            "behaviour_logp": lambda: np.asarray(self.logps, np.float32),
            "lstm_h": lambda: self.lstm[0],  # the recurrent state before the chunk's first step
            "lstm_c": lambda: self.lstm[1],
            "priorities": lambda: self.priorities,
        }
        return {name: made[name]() for name in names}
