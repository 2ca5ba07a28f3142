"""The learner's experience, once the gate admitted it: the trainer applies each chunk, the
gate's stream moves on, and what it held is counted (observations, frames, episodes, bytes).
It also says whether the loop should read more now: a trainer that sets the pace (DQN's
replay ratio; learner/algos/base.py's `Paced`) stops the reading while it is ahead on data, so
no credits go back and the actors wait.

A single learner counts into the run's counters as each chunk is applied; a rank of a learner
group counts into a tally of its own, which its turn takes and reduces over the ranks
(learner/rank.py), so that every rank adds the same sums at the same turn.
"""
from __future__ import annotations

from typing import Callable

from learner.algos.base import Paced, Progress, Trainer
from learner.gate import Chunk, Gate
from learner.run.metrics import Stats
from learner.run.runstate import RunCounters


class Experience:
    def __init__(self, trainer: Trainer, gate: Gate, counters: RunCounters, progress: Callable[[], Progress],
                 tally: bool = False):
        """counters: the run's; tally: count into a tally of this rank's instead (`take`)."""
        self.trainer, self.gate, self.progress = trainer, gate, progress
        self.counts = RunCounters() if tally else counters
        self.stats = Stats()  # the last 100 episodes' scores, policy lags, the running epoch's episodes
        self.pace: Paced | None = trainer if isinstance(trainer, Paced) else None
        self.live_actors = 0  # as of the last metrics row: the pace's slack (a chunk per actor) need not be exact

    def ingest(self, chunk: Chunk) -> None:
        """A chunk the gate admitted: the trainer applies it, then its stream moves on."""
        got = self.trainer.ingest(chunk, self.progress())
        summary = self.gate.applied(chunk, got.tail)
        episodes = [] if summary is None else [summary]
        c = self.counts
        c.observations += got.transitions
        c.frames += chunk.frames_played
        c.episodes += len(episodes)
        self.stats.chunk(chunk.lag, episodes)

    def read_bytes(self, n: int) -> None:
        self.counts.wire_bytes += n

    def may_ingest(self) -> bool:
        return self.pace is None or self.pace.may_ingest(self.progress(), self.live_actors)

    def set_pace(self, pace: Paced | None) -> None:
        """Who sets the pace of reading (a learner group's rank: its trainer, once grouped)."""
        self.pace = pace

    def take(self) -> dict:
        """A rank's tally since its last turn (observations, frames, episodes, wire_bytes), and a fresh one."""
        read, self.counts = self.counts.as_dict(), RunCounters()
        return read

    def figures(self) -> dict:
        return self.stats.figures()
