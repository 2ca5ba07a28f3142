"""When DQN trains, and how fast the learner reads experience for it: learning starts after
--dqn.learning_starts observations, once the replay memory (empty again after a restart without
a replay snapshot) holds as many transitions again; then updates follow the replay ratio
(--dqn.replay_ratio: updates per observation; 0: as fast as it can), and while the learner is
ahead on data by more than a chunk per actor it stops reading (`may_ingest`: without credits the
actors wait for it).

A single learner counts the ratio from the start of this process, or of learning. In a learner
group (learner/lockstep.py) the counters and updates are the group's, each update a batch of
every rank, counted from the group's first update in this process; a rank's shard gives
batches once it holds its share of learning_starts (`share`).

It owns those starting points; it reads the memory's size and the updates made through the two
functions it is handed.
"""
from __future__ import annotations

import logging
from typing import Callable

from learner.algos.base import Progress
from learner.algos.dqn.config import DQNConfig

log = logging.getLogger("learner")


class Pace:
    def __init__(self, d: DQNConfig, chunk_steps: int, held: Callable[[], int], updates: Callable[[], int]):
        """held: the transitions the replay memory holds; updates: the updates made so far."""
        self.d, self.chunk_steps = d, chunk_steps
        self.held, self.updates = held, updates
        self._learning = None  # unknown until the first call in this process
        self._obs0 = self._updates0 = 0  # the replay ratio counts from here
        self.ranks = 1  # learners in its group (learner/lockstep.py)
        self._round0 = None  # in a group: (observations, updates) when learning started

    def learning(self, at: Progress) -> bool:
        """Whether learning has started: it starts after learning_starts observations, and once
        the replay holds as many transitions again. The replay ratio is counted from the
        start of this process, or of learning."""
        d = self.d
        now = at.observations >= d.learning_starts and self.held() >= max(1, min(d.learning_starts, d.replay_capacity))
        if self._learning is None or (now and not self._learning):
            if now and self._learning is not None:
                log.info("training starts at %d observations", at.observations)
            self._obs0, self._updates0 = at.observations, self.updates()
            self._learning = now
        return now

    def due(self, at: Progress) -> bool:
        """Whether an update is due now (a single learner)."""
        ratio = self.d.replay_ratio
        if not self.learning(at):
            return False
        return not (ratio > 0 and self.updates() - self._updates0 >= ratio * (at.observations - self._obs0))

    def may_ingest(self, at: Progress, live_actors: int) -> bool:
        ratio = self.d.replay_ratio
        if ratio <= 0:
            return True
        if self.ranks > 1:  # the group's counters and updates, each update a batch of every rank
            if self._round0 is None or self.held() < self.share():
                return True  # (a shard that cannot give batches yet fills)
            (obs0, updates0), slack = self._round0, self.chunk_steps * max(1, live_actors) * self.ranks
        elif not self.learning(at):
            return True
        else:
            obs0, updates0, slack = self._obs0, self._updates0, self.chunk_steps * max(1, live_actors)
        # Ahead on data by more than a chunk per actor: stop reading; without credits the
        # actors wait for the learner.
        return at.observations - obs0 <= self.ranks * (self.updates() - updates0) / ratio + slack

    # -- in a learner group ---------------------------------------------------------------
    def wants_update(self, at: Progress) -> bool:
        """This rank's vote for the group's update: once its shard holds its share of
        learning_starts, whether an update is due by the group's counters and updates."""
        if at.observations < self.d.learning_starts or self.held() < self.share():
            return False
        if self._round0 is None or self.d.replay_ratio <= 0:
            return True
        obs0, updates0 = self._round0
        return self.ranks * (self.updates() - updates0) < self.d.replay_ratio * (at.observations - obs0)

    def share(self) -> int:
        """What a shard holds before it gives batches: its share of learning_starts."""
        return max(1, min(self.d.learning_starts // self.ranks, self.d.replay_capacity))

    def stepped(self, at: Progress, before: int) -> None:
        """The group stepped (the same turn on every rank), from `before` updates: the pace
        counts from its first step in this process."""
        if self._round0 is None:
            self._round0 = (at.observations, before)
            log.info("training starts at %d observations of the group", at.observations)
