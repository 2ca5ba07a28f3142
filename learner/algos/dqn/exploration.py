"""DQN's exploration schedule (thesis 5.4): epsilon is epsilon_start until learning starts, then
annealed over --dqn.epsilon_anneal_frames game frames, counted by the run's global frame count
from the frame count when the run first reached --dqn.learning_starts observations.

It owns that starting frame count (`anneal_start_frames`, -1: not yet), which a checkpoint keeps
so a resumed run goes on annealing where it was; the epsilon of a number of frames since is the
update step's (learner/algos/dqn/update.py: DQN.epsilon).
"""
from __future__ import annotations

from typing import Callable

from learner.algos.base import Progress


class Exploration:
    def __init__(self, learning_starts: int, epsilon: Callable[[int | None], float]):
        """epsilon: the epsilon of the frames since annealing began (None: not yet)."""
        self.learning_starts, self.of = learning_starts, epsilon
        self.anneal_start_frames = -1  # the global frame count when annealing began (thesis 5.4)

    def epsilon(self, at: Progress) -> float:
        if self.anneal_start_frames < 0 and at.observations >= self.learning_starts:
            self.anneal_start_frames = at.frames
        start = self.anneal_start_frames
        return self.of(None if start < 0 else at.frames - start)
