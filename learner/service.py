"""The learner service: one process, one loop, three sockets, composed of parts that each keep
their own state and are handed, when they are made, only what they use:
- the sockets (learner/wire.py), what is answered on them (learner/desk.py), the gate every
  chunk passes before the trainer sees it (learner/gate.py) and the actor table
  (learner/actors.py: registration, liveness, credits);
- the algorithm's trainer (learner/algos/), fed by the experience part (learner/experience.py:
  ingest, counts, the pace of reading);
- the weights going out and the exploration rate (learner/publisher.py);
- the run (learner/run/): its counters and files (runstate.py), checkpoints and resuming
  (checkpoints.py), the end of each epoch (epoch_ends.py) and its evaluation
  (evaluations.py), the metrics row (metrics.py);
- hooks beside the loop that take each weights broadcast (the policy service; learner/hooks.py);
- in a learner group, its part in the group (learner/rank.py).

Each turn of the loop answers control messages, reads chunks through the gate, trains, and
publishes weights when they changed (at most every `publish_interval_s`; docs/architecture.md).
A trainer that sets the pace (DQN's replay ratio) stops the loop reading experience while it is
ahead on data: no credits go back, so the actors wait (never an unbounded queue).
"""
from __future__ import annotations

import dataclasses
import logging
import os

import torch

from common import devices
from common.config import EVAL_SEED, Config
from common.cores import available_cores
from common.heap import keep_freed_memory
from common.logs import Rejections
from learner.actors import ActorSeeds, ActorTable
from learner.algos import registry
from learner.algos.group import Group
from learner.catalogue import catalogue
from learner.desk import Desk
from learner.experience import Experience
from learner.gate import Gate
from learner.hooks import Hook
from learner.lockstep import rank_address, rank_port
from learner.loop import Loop, Parts
from learner.placement import Placement, place
from learner.publisher import Exploration, Publisher
from learner.rank import Rank
from learner.run.checkpoints import Checkpoints
from learner.run.disk import DiskWrites
from learner.run.epoch_ends import EpochEnds
from learner.run.epochs import EpochLog
from learner.run.evaluations import Evaluations
from learner.run.metrics import MetricRow, run_figures
from learner.run.runstate import RunState
from learner.telemetry import Telemetry
from learner.wire import Wire
from protos.experience import ObsSpec

log = logging.getLogger("learner")


class Learner:
    def __init__(self, cfg: Config, run_dir: str, spec: ObsSpec, action_names: list, resume: bool = False,
                 hooks: tuple[Hook, ...] = (), beside: int = 0, group: Group | None = None, run_id: str | None = None,
                 placement: Placement | None = None):
        """beside: actor processes on this host (`doomfleet train`'s); with --run.torch_threads 0 the
        learner's torch threads take only the cores they leave (at least 1): a thread more than the
        cores waits at every parallel op for one descheduled. group: the learner group this is a
        rank of, run_id: the group's run; placement: its ports and device (learner/placement.py)."""
        cfg.freeze()  # read from here on, never written (Config.thawed_copy() for another)
        self.cfg, self.run_dir, self.action_names = cfg, run_dir, list(action_names)
        self.placement = p = placement or place(cfg)
        algorithm = registry.of(cfg)
        self.net, self.spec = algorithm.network(cfg, spec)
        torch.set_num_threads(cfg.run.torch_threads or max(1, available_cores() - beside))
        devices.prepare(p.device, cfg.run.amp)
        if cfg.run.keep_heap and not keep_freed_memory():
            log.info("--run.keep_heap: this C library has no glibc mallopt; its own allocator stays")
        self.trainer = trainer = algorithm.trainer(cfg, self.net, self.spec, p.device)
        self.rank = None if group is None else Rank(group, trainer, self._learning(algorithm), self._rank_address)
        self.run_state = RunState(run_dir, cfg.run.keep_checkpoints, run_id)
        progress = self.run_state.progress
        self.actors = ActorTable(cfg.service.actor_timeout_s, bind_keys=bool(cfg.service.keys))
        self.rejected = Rejections(log, "message")
        self.gate = Gate(algorithm.rules(cfg, self.spec), self.actors)
        self.experience = Experience(trainer, self.gate, self.c, progress, tally=group is not None)
        if self.rank is not None:
            self.experience.set_pace(self.rank.pace)
        self.explore = Exploration(trainer, progress)
        self.wire = Wire(cfg.service, p.ports)
        self.publisher = Publisher(self.wire, trainer, self.run_state.next_version,
                                   {"algo": algorithm.name, "net": self.net}, hooks)
        self.checkpoints = Checkpoints(self.run_state, trainer, algorithm.name, algorithm.policy_key, self.net,
                                       cfg.run.checkpoint_interval_s)
        epoch_log = EpochLog(run_dir)
        self.disk = DiskWrites()  # what a full disk refuses: said, counted, trained on
        self.evals = Evaluations(epoch_log, os.path.join(run_dir, "config.json"), registry.eval_size(cfg),
                                 cfg.run.seed + EVAL_SEED, enabled=cfg.run.evaluate and p.rank == 0,
                                 epsilon=algorithm.eval_epsilon(cfg), disk=self.disk)
        self.epochs = EpochEnds(registry.epoch_size(cfg), cfg.run.epochs, self.run_state, trainer,
                                self.experience.stats, self.checkpoints, self.evals, epoch_log,
                                lambda: {"charts/epsilon": self.explore.epsilon}, self.disk)
        settings = registry.actor_settings(cfg, algorithm)  # each rank's actors play other games than another rank's
        settings = dataclasses.replace(settings, seed=settings.seed + 1_000_003 * p.rank)
        self.desk = Desk(self.wire, self.actors, self.gate, self.rejected, {
            "run_id": self.run_state.run_id, "algo": algorithm.name, "settings": settings.to_wire(),
            "net": self.net, "ports": {"experience": p.ports.experience, "weights": p.ports.weights}},
            settings.send_window, ActorSeeds(cfg.run.seed, p.rank, self.run_state.count_start()))
        self.telemetry = Telemetry(cfg.service.host, p.ports.metrics, catalogue()) if p.ports.metrics else None
        self.row = MetricRow(run_dir, epoch_log, [self._run_figures, self.actors.figures, self.experience.figures,
                                                  self._rejections, self.checkpoints.figures, self.disk.figures,
                                                  self.wire.figures,
                                                  *(h.metrics for h in hooks), trainer.metrics,
                                                  *([self.rank.metrics] if self.rank else [])], self.telemetry,
                             algorithm.progress, self.disk)
        self.stopping = False  # set by a signal: the loop ends at its next turn (a group's: the turn its ranks agree on)
        self.loop = Loop(Parts(self.wire, self.desk, self.actors, trainer, self.experience, self.explore, self.publisher,
                               self.run_state, self.checkpoints, self.epochs, self.evals, self.row, self.telemetry,
                               self.rank), cfg.run, registry.run_budget(cfg), cfg.service.host, p.ports,
                         lambda: self.stopping)
        self._resume(resume)

    def run(self, max_seconds: float | None = None) -> dict:
        """Serve and train until the budget is spent or a stop (learner/loop.py); the last metrics row."""
        return self.loop.run(max_seconds)

    finished = property(lambda self: self.loop.finished)  # the budget is spent: actors are told to leave
    final_failed = property(lambda self: self.loop.final_failed)  # its final checkpoint could not be written

    c = property(lambda self: self.run_state.c)  # the run's counters (a group's: every rank's, as of the last turn)
    replay = property(lambda self: self.trainer.replay)  # a replay trainer's memory

    def _learning(self, algorithm) -> dict:
        """What every rank of a group must share (lockstep.learn_alike)."""
        every = self.cfg.to_dict()
        return {"algo": algorithm.name, "net": self.net, "section": every.get(self.cfg.run.algo), "env": every["env"],
                "budget": registry.run_budget(self.cfg), "seed": self.cfg.run.seed}

    def _rank_address(self, rank: int) -> str:
        return rank_address(self.cfg.group.addresses, rank, rank_port(self.cfg, rank))

    def _resume(self, resume: bool) -> None:
        """From the run directory's latest checkpoint (a group: from the newest turn every rank
        holds and loads, then every rank from one turn)."""
        if self.rank is not None:
            self.rank.serve(self.desk, self.loop.answer_actors)
            state = self.rank.resume(self.run_state)
            resume = state is not None
        if resume:
            self.checkpoints.restore(self.run_state.load_latest() if self.rank is None else state)
            self.explore.update()
            self.evals.pending_from_disk(self.c.epoch)
        if self.rank is not None:
            self.rank.start(self.c)

    def _run_figures(self) -> dict:
        return run_figures(self.run_state, self.trainer.updates, registry.run_budget(self.cfg), self.cfg.run.epochs,
                           self.explore.epsilon)

    def _rejections(self) -> dict:
        return {"wire/rejected": self.rejected.total, "wire/rejected_by_policy_service": 0,
                **{f"wire/rejected/{k}": v for k, v in self.rejected.counts.items()}}

