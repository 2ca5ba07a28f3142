"""The learner's loop over its parts (learner/service.py composes them; docs/architecture.md).

Each turn answers control messages, reads chunks through the gate while the pace allows,
trains (a learner group: takes the group's turn, learner/rank.py), publishes the weights when
they changed, writes a metrics row every --run.progress_interval_s, ends the epochs the run's
observations passed, and writes a checkpoint when one is due. Its end writes the final
checkpoint and row, tells the actors the run is over, and with --run.when_done serve goes on
answering until stopped.
"""
from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass
from typing import Callable

import zmq

from common.config import RunConfig
from learner.actors import ActorTable
from learner.algos.base import Trainer
from learner.desk import Desk, Facts
from learner.experience import Experience
from learner.placement import Ports
from learner.publisher import Exploration, Publisher
from learner.rank import Rank
from learner.run.checkpoints import Checkpoints
from learner.run.epoch_ends import EpochEnds
from learner.run.evaluations import Evaluations
from learner.run.metrics import MetricRow
from learner.run.runstate import RunState
from learner.telemetry import Telemetry
from learner.wire import Wire

log = logging.getLogger("learner")


@dataclass(frozen=True)
class Parts:
    """What the loop drives, each part keeping its own state."""

    wire: Wire
    desk: Desk
    actors: ActorTable
    trainer: Trainer
    experience: Experience
    explore: Exploration
    publisher: Publisher
    run_state: RunState
    checkpoints: Checkpoints
    epochs: EpochEnds
    evals: Evaluations
    row: MetricRow
    telemetry: Telemetry | None
    rank: Rank | None


class Loop:
    def __init__(self, parts: Parts, run: RunConfig, budget: int, host: str, ports: Ports,
                 should_stop: Callable[[], bool]):
        self.p, self.r, self.budget, self.host, self.ports, self.should_stop = parts, run, budget, host, ports, should_stop
        self.finished = False  # the budget is spent: actors are told to leave
        self.final_failed = False  # the final checkpoint could not be written (a full disk): resume from the last good one

    @property
    def c(self):
        return self.p.run_state.c

    def facts(self) -> Facts:
        return Facts(self.c.version, self.p.explore.epsilon, self.c.frames, self.finished)

    def run(self, max_seconds: float | None = None) -> dict:
        p, ctx = self.p, zmq.Context()
        p.wire.bind(ctx, p.publisher.hooks)
        self._publish()
        for hook in p.publisher.hooks:
            hook.start()
        if p.telemetry is not None:
            p.telemetry.start()
            p.telemetry.ready = True  # bound, and the first weights are out
        p.row.start(self.c.frames, p.trainer.updates)
        log.info("learner %s listening on %s:%d (experience %d, weights %d)", p.run_state.run_id, self.host,
                 self.ports.control, self.ports.experience, self.ports.weights)
        row, over = {}, self.c.observations >= self.budget  # resumed after its end (a job started again): no new checkpoint
        if over:
            log.info("run %s is over (%d of %d observations)", p.run_state.run_id, self.c.observations, self.budget)
        ended = False  # the loop ran out without an error
        try:
            row = self._turns(max_seconds) or row
            ended = True
        finally:
            row = self._close(ctx, over, ended) or row
        return row

    def _turns(self, max_seconds: float | None) -> dict:
        p, r, row = self.p, self.r, {}
        started = last_pub = last_progress = time.monotonic()
        # a group's ranks stop at the turn they agree on (its stopping vote), never alone
        while (p.rank is not None or not self.should_stop()) and self.c.observations < self.budget:
            now = time.monotonic()
            late = max_seconds is not None and now - started > max_seconds
            if p.telemetry is not None:
                p.telemetry.last_beat = now
            if late and p.rank is None:
                break
            p.desk.serve_control(self.facts())
            ingested = p.desk.read_chunks(8, p.experience.may_ingest, p.experience.ingest, self.c.version)
            p.experience.read_bytes(p.wire.take_bytes_in())
            publish, checkpoint = now - last_pub >= r.publish_interval_s, p.checkpoints.due(now)
            if p.rank is None:
                p.explore.update()
                trained = p.trainer.train(p.run_state.progress())
            else:  # the group's turn: rank 0's publish and checkpoint are everybody's
                trained, publish, checkpoint, stop = self._group_turn(publish, checkpoint, late)
                if stop:
                    break
            if publish and p.publisher.changed():
                self._publish()
                last_pub = now
            if now - last_progress >= r.progress_interval_s:
                row = self._report()
                last_progress = now
                p.evals.poll()
            if ingested:
                p.epochs.due()
            if checkpoint:
                self._align()
                p.checkpoints.periodic(now)
            if not trained and not ingested:
                p.wire.wait(5)
        return row

    def _group_turn(self, publish: bool, checkpoint: bool, late: bool) -> tuple:
        """(updated, publish, checkpoint, stop) of the group's turn: every rank's reads are
        added to the run's counters alike, and every rank takes the update together."""
        p = self.p
        t = p.rank.turn(p.experience.take(), p.run_state.progress(), self.should_stop() or late, publish, checkpoint,
                        len(p.actors.staying()))
        self.c.add(t.read)
        p.explore.update()
        if t.read["observations"]:
            p.epochs.due()
        return t.update and p.rank.update(p.run_state.progress()), t.publish, t.checkpoint, t.stop

    def _close(self, ctx: zmq.Context, over: bool, ended: bool) -> dict | None:
        """The end of the loop: a final checkpoint and row (unless the run was over before it
        started, or a group broke: it resumes from a turn all ranks hold), the farewell, and
        with --run.when_done serve, the final weights served until stopped."""
        p, serve, row, stay = self.p, self.r.when_done == "serve", None, False
        self.finished = self.c.observations >= self.budget
        if p.telemetry is not None:  # stopping: no new actors (staying, it answers clients: still ready)
            p.telemetry.ready = self.finished and serve
        p.run_state.bank_time()
        try:
            if not over and (ended or p.rank is None):
                self._align()
                if self.finished and p.publisher.changed():
                    self._publish()  # the final weights, to the actors and to the policy service
                try:
                    p.checkpoints.save(final=True)
                except OSError as e:
                    self.final_failed, self.finished = True, False  # actors wait for the learner that resumes
                    log.error("the final checkpoint could not be written (%s): the run resumes from its last good "
                              "checkpoint once the disk has room", e.strerror or e)
                row = self._report()
            p.row.close()
            stay = ended and self.finished and serve and not self.final_failed  # only after a final checkpoint that succeeded
        finally:
            if self.finished:
                p.desk.farewell(self.facts())
                if stay:  # stay up: the policy service answers with the final weights
                    log.info("run over: serving its final weights until stopped (--run.when_done serve)")
                    p.desk.stay(self.facts(), self._beat, self.should_stop)
            for hook in p.publisher.hooks:
                hook.stop()
            if p.telemetry is not None:
                p.telemetry.stop()
            p.wire.close()
            ctx.destroy(linger=0)
        p.evals.finish(self.finished, should_stop=self.should_stop)
        return row

    def _publish(self) -> None:
        self.p.publisher.publish(self.p.explore.epsilon, self.c.frames)

    def _report(self) -> dict:
        p = self.p
        row = p.row.report(self.c.observations)
        p.experience.live_actors = row["actors/live"]
        p.actors.prune()
        p.actors.write(os.path.join(p.run_state.run_dir, "actors.json"), self.c.version)
        return row

    def _align(self) -> None:
        """In a group: every rank's weights and optimizer state made rank 0's (Rank.align)."""
        if self.p.rank is not None:
            self.p.rank.align()

    def answer_actors(self) -> None:
        """A group's rank, while a collective waits: its actors answered (once its sockets are bound)."""
        if self.p.wire.control is not None:
            self.p.desk.serve_control(self.facts())

    def _beat(self) -> None:
        if self.p.telemetry is not None:
            self.p.telemetry.last_beat = time.monotonic()
        self.p.evals.poll()
