"""One learner's part in a learner group (--group.learners K; the turn itself: learner/lockstep.py).

A Rank talks to the learner it is part of through a small interface, never through the
learner's attributes: its trainer (the `Grouped` role of learner/algos/base.py), the tally of
what this rank read since its last turn (handed to `turn`), the sums every rank adds to the
run's counters (its return), the pace it sets for reading experience (`pace`), and a callback
that answers this rank's actors while a collective waits for a slower rank.

It is made once the trainer is, before anything is read: it checks that the ranks learn alike
and puts the trainer in the group. Then rank 0 takes over placing new actors on the ranks
(`serve`), the newest turn every rank holds a checkpoint of is found (`resume`), and the ranks
start from one turn (`start`: the same counts, versions above any rank's, rank 0's weights).
In the loop, each turn of every rank is one `turn`: the group's counters and votes, rank 0's
decisions, then the update every rank takes together (`update`).
"""
from __future__ import annotations

import logging
import time
from typing import Callable, NamedTuple

import torch

from common.checkpoint import CheckpointError
from common.config import ConfigError
from common.metric_names import Metric
from learner.algos.base import Grouped, Paced, Progress, Trainer
from learner.algos.group import Group
from learner.lockstep import READ, Lockstep, Placer, agree, common_turn, learn_alike
from learner.run.runstate import RunCounters, RunState

log = logging.getLogger("learner")

METRICS = (
    Metric("group/rank", "this learner's rank"),
    Metric("group/drift", "at the last alignment (the start, each checkpoint), the largest difference between this "
           "rank's weights or optimizer state and rank 0's, which then replaced them: rounding (about 1e-7), or 0; "
           "anything larger is a defect to report"),
    Metric("group/wait_s", "seconds this rank spent in the group's collectives since it started: waiting for "
           "slower ranks, and the all-reduces themselves", "counter"),
)


class Turn(NamedTuple):
    read: dict  # what every rank read since its last turn, summed: the run's counters add it
    update: bool  # some rank wants an update: every rank takes part in it (Rank.update)
    publish: bool  # rank 0's say
    checkpoint: bool  # rank 0's say
    stop: bool  # some rank is stopping: the group stops at this turn


class Rank:
    def __init__(self, group: Group, trainer: Trainer, learning: dict, address: Callable[[int], str]):
        """learning: what every rank must share (the algorithm by name, its network and settings,
        the game's, the budget; lockstep.learn_alike); address(rank) -> where actors reach that rank."""
        if not isinstance(trainer, Grouped):
            raise ConfigError(f"{learning.get('algo')} cannot learn in a group of learners: --group.learners 1")
        learn_alike(group, learning)
        trainer.grouped(group)
        self.pace: Paced | None = trainer if isinstance(trainer, Paced) else None  # (a grouped trainer may pace)
        group.waiting = self._while_waiting
        self.trainer, self.group, self.lockstep = trainer, group, Lockstep(group)
        self.placer = Placer(group.size, address) if group.rank == 0 else None  # where each new actor goes
        self.answer: Callable[[], None] | None = None  # answers this rank's actors (once its sockets are bound)
        self.drift = 0.0  # this rank's largest difference from rank 0's weights at the last alignment

    def serve(self, desk, answer: Callable[[], None]) -> None:
        """Once the learner's desk is made: rank 0 sends each new actor to the rank with the
        fewest (its hello answered with that rank's address); answer() serves the desk's
        control socket while a collective waits."""
        if self.placer is not None:
            desk.place = lambda: self.placer(time.monotonic())
        self.answer = answer

    def resume(self, run_state: RunState) -> dict | None:
        """The checkpoint of the newest turn every rank holds and can read; a turn some rank's
        file of fails to load (damaged, its checksum wrong) is set aside and the one before
        tried. None: no rank holds one (the group starts afresh)."""
        group, turns, tried = self.group, run_state.checkpoints_by_turn(), set()
        while True:
            turn = common_turn(group, [t for t in turns if t not in tried])
            if turn is None:
                if tried:
                    raise CheckpointError(f"no turn every rank holds a readable checkpoint of (tried {sorted(tried)})")
                return None
            try:
                state, ok = run_state.load_at(turn), 1.0
            except CheckpointError as e:
                log.error("this rank's checkpoint of the turn at %d observations, %d updates does not load (%s); "
                          "the group tries the turn before", turn[0], turn[1], e)
                state, ok = None, 0.0
            if all(t.item() for t in group.gather(torch.tensor([ok], dtype=torch.float64))):
                return state
            tried.add(turn)

    def start(self, counters: RunCounters) -> None:
        """Once the learner is built (and resumed): the ranks start from one turn, with the same
        counts everywhere, above every version any rank published (a rank that outlived another
        by a turn may have published one more), and from rank 0's weights, to the last bit."""
        agree(self.group, {"updates": self.trainer.updates, "observations": counters.observations})
        every = self.group.gather(torch.tensor([float(counters.version)], dtype=torch.float64))
        counters.version = max(int(v) for v in every)
        self.align()

    def align(self) -> None:
        """Every rank's weights and optimizer state made rank 0's (Group.align), where the ranks
        must hold the same to the last bit (the start, each checkpoint); the drift from rank 0
        before it is this rank's metrics' group/drift."""
        self.drift = self.trainer.align()

    def turn(self, read: dict, at: Progress, stopping: bool, publish: bool, checkpoint: bool, actors: int) -> Turn:
        """The group's turn: this rank's tally `read` since its last turn and its votes (an
        update, stopping) against every rank's, and rank 0's decisions (publish, checkpoint);
        actors: this rank's live ones, for placing new actors."""
        t = self.lockstep.turn(read, {"wants_update": self.trainer.wants_update(at), "stopping": stopping},
                               {"publish": publish, "checkpoint": checkpoint}, actors)
        if self.placer is not None:
            self.placer.counted(t["actors"])
        return Turn({k: t[k] for k in READ}, t["wants_update"] > 0, t["publish"], t["checkpoint"], t["stopping"] > 0)

    def update(self, at: Progress) -> bool:
        """This rank's part of the group's update (a round every rank takes)."""
        return self.trainer.group_round(at)

    def _while_waiting(self) -> None:
        """While a collective waits for slower ranks: this rank's actors are answered."""
        if self.answer is not None:
            self.answer()
        time.sleep(0.0005)

    def metrics(self) -> dict:
        return {"group/rank": self.group.rank, "group/drift": self.drift, "group/wait_s": self.group.wait_s}
