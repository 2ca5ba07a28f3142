"""One learner's part in a learner group (--group.learners K; the turn itself: learner/lockstep.py).

A Rank is made with its learner, before anything is read: it checks that the ranks learn alike
and puts the trainer in the group. Then, as the learner is built, rank 0 takes over placing new
actors on the ranks (`serve`), the newest turn every rank holds a checkpoint of is found
(`resume`), and the ranks start from one turn (`start`: the same counts, versions above any
rank's, rank 0's weights). In the loop, each turn of every rank is
one `turn`: the group's counters and votes, rank 0's decisions, and the update every rank takes
together. While a collective waits for a slower rank, this rank's actors are still answered.
"""
from __future__ import annotations

import logging
import time

import torch

from common.checkpoint import CheckpointError
from common.config import ConfigError
from learner.algos import registry
from learner.algos.base import Grouped, Paced
from learner.algos.group import Group
from learner.lockstep import READ, Lockstep, Placer, agree, common_turn, learn_alike, rank_address
from learner.run.runstate import RunCounters

log = logging.getLogger("learner")


class Rank:
    def __init__(self, learner, group: Group):
        """learner: the learner.service.Learner this is the part of; its trainer is made."""
        trainer, cfg = learner.trainer, learner.cfg
        if not isinstance(trainer, Grouped):
            raise ConfigError(f"{learner.algorithm.name} cannot learn in a group of learners: --group.learners 1")
        every = cfg.to_dict()
        learn_alike(group, {"algo": learner.algorithm.name, "net": learner.net, "section": every.get(cfg.run.algo),
                            "env": every["env"], "budget": registry.run_budget(cfg), "seed": cfg.run.seed})
        trainer.grouped(group)
        learner.paced = trainer if isinstance(trainer, Paced) else None  # (a grouped trainer may pace)
        group.waiting = self.while_waiting
        self.learner, self.group, self.lockstep = learner, group, Lockstep(group)
        self.placer = None  # rank 0's: where each new actor goes (start)
        self.drift = 0.0  # this rank's largest difference from rank 0's weights at the last alignment

    def serve(self, desk) -> None:
        """Once the learner's desk is made: rank 0 sends each new actor to the rank with the
        fewest (its hello answered with that rank's address)."""
        if self.group.rank == 0:
            g, port = self.learner.cfg.group, self.learner.cfg.service.port
            self.placer = Placer(self.group.size, lambda r: rank_address(g.addresses, r, port + r * g.port_stride))
            desk.place = lambda: self.placer(time.monotonic())

    def resume(self) -> dict | None:
        """The checkpoint of the newest turn every rank holds and can read; a turn some rank's
        file of fails to load (damaged, its checksum wrong) is set aside and the one before
        tried. None: no rank holds one (the group starts afresh)."""
        run_state, group = self.learner.run_state, self.group
        turns, tried = run_state.checkpoints_by_turn(), set()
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

    def start(self) -> None:
        """Once the learner is built (and resumed): the ranks start from one turn, with the same
        counts everywhere, above every version any rank published (a rank that outlived another
        by a turn may have published one more), and from rank 0's weights, to the last bit."""
        learner, group = self.learner, self.group
        agree(group, {"updates": learner.trainer.updates, "observations": learner.c.observations})
        learner.c.version = max(int(v) for v in group.gather(torch.tensor([float(learner.c.version)], dtype=torch.float64)))
        self.align()

    def align(self) -> None:
        """Every rank's weights and optimizer state made rank 0's (Group.align), where the ranks
        must hold the same to the last bit (the start, each checkpoint); the drift from rank 0
        before it is this rank's metrics' group/drift."""
        self.drift = self.learner.trainer.align()

    def turn(self, publish: bool, checkpoint: bool, late: bool) -> tuple:
        """The group's turn: its counters, its update (a round every rank takes), rank 0's
        decisions; returns (updated, publish, checkpoint, stop)."""
        learner = self.learner
        trainer, at = learner.trainer, learner.run_state.progress()
        t = self.lockstep.turn(learner.tally.as_dict(), {"wants_update": trainer.wants_update(at),
                                                           "stopping": learner.stopping or late},
                               {"publish": publish, "checkpoint": checkpoint}, len(learner.actors.staying()))
        learner.tally = RunCounters()  # what this rank reads until its next turn
        if self.placer is not None:
            self.placer.counted(t["actors"])
        for k in READ:
            setattr(learner.c, k, getattr(learner.c, k) + t[k])
        learner.update_epsilon()
        if t["observations"]:
            learner.epochs_due()
        updated = t["wants_update"] > 0 and trainer.group_round(learner.run_state.progress())
        return updated, t["publish"], t["checkpoint"], t["stopping"] > 0

    def while_waiting(self) -> None:
        """While a collective waits for slower ranks: this rank's actors are answered."""
        learner = self.learner
        wire = getattr(learner, "wire", None)  # (collectives of the start come before the sockets)
        if wire is not None and wire.control is not None:
            learner.desk.serve_control(learner.facts())
        time.sleep(0.0005)

    def metrics(self) -> dict:
        return {"group/rank": self.group.rank, "group/drift": self.drift, "group/wait_s": self.group.wait_s}
