"""The learner service: one process, one loop, three sockets, composed of parts that each keep
their own state: the sockets (learner/wire.py), what is answered on them (learner/desk.py) and
the gate every chunk passes before the trainer sees it (learner/gate.py); the algorithm's record
and trainer (learner/algos/); the actor table (learner/actors.py: registration, liveness,
credits); the run (learner/run/: counters, checkpoints, replay snapshots, versions, the running
figures, epochs and their evaluations); hooks beside the loop that take each weights broadcast
(the policy service; learner/hooks.py); in a learner group, its part in the group
(learner/rank.py).

Each turn of the loop answers control messages, reads chunks through the gate, trains, and
publishes weights when they changed (at most every `publish_interval_s`; docs/architecture.md).
A trainer that sets the pace (DQN's replay ratio) stops the loop reading experience while it is
ahead on data: no credits go back, so the actors wait (never an unbounded queue).
"""
from __future__ import annotations

import dataclasses
import logging
import os
import time

import torch
import zmq

from common import devices
from common.checkpoint import CheckpointError
from common.config import EVAL_SEED, Config
from common.cores import available_cores
from common.heap import keep_freed_memory
from common.logs import Rejections
from common.networks import to_arrays
from learner.actors import ActorSeeds, ActorTable
from learner.algos import registry
from learner.algos.base import Explores, Paced, Replays
from learner.algos.group import Group
from learner.desk import Desk, Facts
from learner.gate import Chunk, Gate
from learner.hooks import Hook
from learner.rank import Rank
from learner.run.epochs import EpochLog, write_train
from learner.run.evaluations import Evaluations
from learner.run.metrics import Reporter, Stats
from learner.run.runstate import RunCounters, RunState
from learner.telemetry import Telemetry
from learner.wire import Wire
from protos.experience import ObsSpec

log = logging.getLogger("learner")


class Learner:
    def __init__(self, cfg: Config, run_dir: str, spec: ObsSpec, action_names: list, resume: bool = False,
                 hooks: tuple[Hook, ...] = (), beside: int = 0, group: Group | None = None, run_id: str | None = None):
        """beside: actor processes on this host (`doomfleet train`'s); with --run.torch_threads 0 the
        learner's torch threads take only the cores they leave (at least 1): a thread more than the
        cores waits at every parallel op for one descheduled. group: the learner group this is a
        rank of (learner/lockstep.py; its ports already its own), run_id: the group's run."""
        self.cfg, self.run_dir, self.action_names = cfg, run_dir, list(action_names)
        self.algorithm = registry.of(cfg)
        self.net, self.spec = self.algorithm.network(cfg, spec)
        torch.set_num_threads(cfg.run.torch_threads or max(1, available_cores() - beside))
        self.device = devices.prepare(cfg.run.device, cfg.run.amp)  # where the trainer computes: it says so
        if cfg.run.keep_heap and not keep_freed_memory():
            log.info("--run.keep_heap: this C library has no glibc mallopt; its own allocator stays")
        self.trainer = self.algorithm.trainer(cfg, self.net, self.spec)
        # the trainer's optional roles, looked up once (a Protocol check is slow for a hot loop)
        self.explores = self.trainer if isinstance(self.trainer, Explores) else None
        self.paced = self.trainer if isinstance(self.trainer, Paced) else None
        self.replays = self.trainer if isinstance(self.trainer, Replays) and self.trainer.snapshots else None
        self.rank = None if group is None else Rank(self, group)  # its part in a learner group
        self.run_state = RunState(run_dir, cfg.run.keep_checkpoints, run_id)
        self.tally = self.c if group is None else RunCounters()  # where ingest counts: the run's counters, or a rank's reads since its last turn
        self.actors = ActorTable(cfg.service.actor_timeout_s, bind_keys=bool(cfg.service.keys))
        self.stats = Stats()
        self.live_actors = 0  # as of the last report: the pace's slack (a chunk per actor) need not be exact
        self.rejected = Rejections(log, "message")
        self.epoch_log = EpochLog(run_dir)
        self.evals = Evaluations(self.epoch_log, os.path.join(run_dir, "config.json"), registry.eval_size(cfg),
                                 cfg.run.seed + EVAL_SEED, enabled=cfg.run.evaluate and (group is None or group.rank == 0),
                                 epsilon=self.algorithm.eval_epsilon(cfg))
        self.hooks = list(hooks)
        s = cfg.service
        self.wire = Wire(s)
        self.gate = Gate(self.algorithm.rules(cfg, self.spec), self.actors)
        settings = registry.actor_settings(cfg, self.algorithm)
        if group is not None:  # each rank's actors play other games than another rank's
            settings = dataclasses.replace(settings, seed=settings.seed + 1_000_003 * group.rank)
        self.desk = Desk(self.wire, self.actors, self.gate, self.rejected, {
            "run_id": self.run_state.run_id, "algo": self.algorithm.name, "settings": settings.to_wire(),
            "net": self.net, "ports": {"experience": s.port + 1, "weights": s.port + 2}}, settings.send_window,
            ActorSeeds(cfg.run.seed, 0 if group is None else group.rank, self.run_state.count_start()))
        self._published_updates = -1
        if self.rank is not None:
            self.rank.serve(self.desk)
        self.telemetry = Telemetry(s.host, s.metrics_port) if s.metrics_port else None
        self.stopping, self.finished = False, False  # finished: the budget is spent, actors are told to leave
        self.epsilon = 0.0
        self.update_epsilon()
        if self.rank is not None:  # a group resumes from the newest turn every rank holds and loads
            state = self.rank.resume()
            resume = state is not None
        if resume:
            self._restore(self.run_state.load_latest() if group is None else state)
            self.evals.pending_from_disk(self.c.epoch)
        if self.rank is not None:  # and its ranks start from one turn
            self.rank.start()

    c = property(lambda self: self.run_state.c)  # the run's counters (a group's: every rank's, as of the last turn)
    replay = property(lambda self: self.trainer.replay)  # a replay trainer's memory

    def update_epsilon(self) -> None:
        if self.explores is not None:
            self.epsilon = self.explores.epsilon(self.run_state.progress())

    # -- state ------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {"algo": devices.to_host(self.trainer.state_dict()), "counters": self.c.as_dict(),
                "run_id": self.run_state.run_id, "net": dict(self.net), "algo_name": self.algorithm.name,
                "policy_key": self.algorithm.policy_key, "torch_rng": torch.get_rng_state()}

    def _restore(self, state: dict) -> None:
        if state.get("net") != self.net or state.get("algo_name") != self.algorithm.name:
            raise CheckpointError(
                f"the checkpoint holds a {state.get('algo_name')} network {state.get('net')}, but this config "
                f"builds a {self.algorithm.name} network {self.net}; resume without changing env/net settings")
        try:
            self.trainer.load_state_dict(state["algo"])
            self.run_state.restore(state["counters"])
            torch.set_rng_state(state["torch_rng"])
        except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as e:
            raise CheckpointError(f"checkpoint does not fit this learner: {str(e)[:300]}") from None
        self._restore_replay(state)
        self.update_epsilon()
        log.info("resumed %s at %d observations, %d updates, weights v%d", self.run_state.run_id,
                 self.c.observations, self.trainer.updates, self.c.version)

    def _restore_replay(self, state: dict) -> None:
        """The replay snapshot the checkpoint names, if asked for. One that is missing, corrupt
        or does not fit is reported and ignored: training then refills the replay."""
        if self.replays is None:
            return
        try:
            n = self.replays.restore_replay(self.run_state.replay_snapshot(state))
        except (CheckpointError, ValueError) as e:
            log.error("replay snapshot not used (%s); the replay memory starts empty", e)
            return
        log.info("replay memory restored: %d transitions", n)

    def save_checkpoint(self, final: bool = False, name: str | None = None, background: bool = False) -> str:
        """A checkpoint (with the replay snapshot, with --dqn.replay_snapshot); periodic ones in the background."""
        name, state = name or self.run_state.periodic_name(self.trainer.updates), self.state_dict()
        arrays = self.replays.replay_arrays(streamed=True) if self.replays is not None else None
        return self.run_state.save(name, state, arrays, final, background)

    # -- epochs (5.4) -------------------------------------------------------------------------
    def epochs_due(self) -> None:
        while self.c.observations >= (self.c.epoch + 1) * registry.epoch_size(self.cfg):
            self._end_epoch()

    def _end_epoch(self) -> None:
        """Keep the epoch's checkpoint and queue its evaluation. The train half of its row is
        written first: a restart from an earlier checkpoint ends the epoch again, and rewrites it."""
        k = self.c.epoch + 1
        figures = {"observations": self.c.observations, "frames": self.c.frames,
                   "updates": self.trainer.updates, "elapsed_s": self.run_state.elapsed_s(), **self.stats.take_epoch(),
                   "charts/epsilon": self.epsilon, "charts/weights_version": self.c.version,
                   "checkpoint": os.path.join(self.run_state.ckpt_dir, f"epoch_{k:04d}.pt")}
        figures.update({key: v for key, v in self.trainer.metrics().items() if key.startswith("losses/")})
        write_train(self.epoch_log, k, figures)
        self.c.epoch = k
        self.save_checkpoint(name=f"epoch_{k:04d}.pt")
        score = "n/a" if figures["train/score_mean"] is None else f"{figures['train/score_mean']:.2f}"
        log.info("epoch %d/%d ended at %d observations (%d frames), train score %s over %d episodes", k,
                 self.cfg.run.epochs, self.c.observations, self.c.frames, score, figures["train/episodes"])
        self.evals.add(k)  # with --run.evaluate false the row is written at once, without eval figures

    # -- experience -------------------------------------------------------------------------
    def ingest(self, chunk: Chunk) -> None:
        """A chunk the gate admitted: the trainer applies it, then its stream moves on."""
        got = self.trainer.ingest(chunk, self.run_state.progress())
        summary = self.gate.applied(chunk, got.tail)
        episodes = [] if summary is None else [summary]
        t = self.tally
        t.observations += got.transitions
        t.frames += chunk.frames_played
        t.episodes += len(episodes)
        self.stats.chunk(chunk.lag, episodes)

    def facts(self) -> Facts:
        return Facts(self.c.version, self.epsilon, self.c.frames, self.finished)

    # -- weights ------------------------------------------------------------------------------
    def weights_changed(self) -> bool:
        return self.trainer.updates != self._published_updates

    def publish(self) -> None:
        """Broadcast the weights (a new version) and hand them to the hooks."""
        version = self.run_state.next_version(self.trainer.updates)
        meta = {"version": version, "epsilon": self.epsilon, "global_frames": self.c.frames,
                "algo": self.algorithm.name, "net": self.net}
        self.wire.publish(meta, to_arrays(self.trainer.model))
        self._published_updates = self.trainer.updates
        for hook in self.hooks:
            hook.on_weights(version, self.trainer.model)

    def may_ingest(self) -> bool:
        return self.paced is None or self.paced.may_ingest(self.run_state.progress(), self.live_actors)

    # -- metrics ------------------------------------------------------------------------------
    def metrics_row(self, reporter: Reporter) -> dict:
        row = {"time/elapsed_s": self.run_state.elapsed_s(),
               "charts/frames": self.c.frames, "charts/observations": self.c.observations,
               "charts/budget": registry.run_budget(self.cfg), "charts/updates": self.trainer.updates,
               **reporter.rates_of(self.c.frames, self.trainer.updates),
               "charts/episodes": self.c.episodes, "charts/epoch": self.c.epoch,
               "charts/epochs": self.cfg.run.epochs, "charts/epsilon": self.epsilon,
               "charts/weights_version": self.c.version, **self.actors.figures(), **self.stats.figures(),
               "charts/rejected": self.rejected.total, "policy/rejected": 0,
               "charts/wire_bytes": self.c.wire_bytes, "charts/checkpoint_failures": self.run_state.writer.failures,
               **self.wire.figures()}
        for part in (*self.hooks, self.trainer):
            row.update(part.metrics())
        if self.rank is not None:
            row.update(self.rank.metrics())
        row.update({f"rejected/{k}": v for k, v in self.rejected.counts.items()})
        return row

    def report(self, reporter: Reporter) -> dict:
        row = self.metrics_row(reporter)
        if self.telemetry is not None:
            self.telemetry.publish(row)
        self.live_actors = row["charts/actors"]
        reporter.report(row, self.c.observations)
        self.actors.prune()
        self.actors.write(os.path.join(self.run_dir, "actors.json"), self.c.version)
        return row

    # -- the loop -----------------------------------------------------------------------------
    def run(self, max_seconds: float | None = None) -> dict:
        ctx = zmq.Context()
        wire, desk = self.wire, self.desk
        wire.bind(ctx, self.hooks)
        self.publish()
        for hook in self.hooks:
            hook.start()
        telemetry = self.telemetry
        if telemetry is not None:
            telemetry.start()
            telemetry.ready = True  # bound, and the first weights are out
        reporter = Reporter(self.run_dir, self.epoch_log, self.c.frames, self.trainer.updates)
        started = last_pub = last_progress = last_ckpt = time.monotonic()
        budget, r = registry.run_budget(self.cfg), self.cfg.run
        log.info("learner %s listening on %s:%d (experience %d, weights %d)", self.run_state.run_id,
                 self.cfg.service.host, self.cfg.service.port, self.cfg.service.port + 1, self.cfg.service.port + 2)
        row, over = {}, self.c.observations >= budget  # resumed after its end (a job started again): no new checkpoint
        if over:
            log.info("run %s is over (%d of %d observations)", self.run_state.run_id, self.c.observations, budget)
        ended = stay = False  # ended: the loop ran out without an error; stay: --run.when_done serve, after it
        try:
            # a group's ranks stop at the turn they agree on (its stopping vote), never alone
            while (self.rank is not None or not self.stopping) and self.c.observations < budget:
                now = time.monotonic()
                if telemetry is not None:
                    telemetry.last_beat = now
                if max_seconds is not None and now - started > max_seconds and self.rank is None:
                    break  # (a group's ranks stop at the turn they agree on)
                desk.serve_control(self.facts())
                ingested = desk.read_chunks(8, self.may_ingest, self.ingest, self.c.version)
                self.tally.wire_bytes += wire.take_bytes_in()
                publish, checkpoint = now - last_pub >= r.publish_interval_s, None
                if self.rank is None:
                    self.update_epsilon()
                    trained = self.trainer.train(self.run_state.progress())
                else:  # the group's turn: rank 0's publish and checkpoint are everybody's
                    late = max_seconds is not None and now - started > max_seconds
                    trained, publish, checkpoint, stop = self.rank.turn(publish, self._checkpoint_due(now, last_ckpt), late)
                    if stop:
                        break
                if publish and self.weights_changed():
                    self.publish()
                    last_pub = now
                if now - last_progress >= r.progress_interval_s:
                    row = self.report(reporter)
                    last_progress = now
                    self.evals.poll()
                if ingested:
                    self.epochs_due()
                if (self._checkpoint_due(now, last_ckpt) if checkpoint is None else checkpoint):
                    self.align()
                    self.run_state.bank_time()
                    self.save_checkpoint(background=True)
                    last_ckpt = now
                if not trained and not ingested:
                    wire.wait(5)
            ended = True
        finally:
            self.finished = self.c.observations >= budget
            if telemetry is not None:  # stopping: no new actors (staying, it answers clients: still ready)
                telemetry.ready = self.finished and r.when_done == "serve"
            self.run_state.bank_time()
            try:
                if not over and (ended or self.rank is None):  # a group that broke resumes from a turn all ranks hold
                    self.align()
                    if self.finished and self.weights_changed():
                        self.publish()  # the final weights, to the actors and to the policy service
                    self.save_checkpoint(final=True)
                    row = self.report(reporter)
                reporter.close()
                stay = ended and self.finished and r.when_done == "serve"  # only after a final checkpoint that succeeded
            finally:
                if self.finished:
                    desk.farewell(self.facts())
                    if stay:  # stay up: the policy service answers with the final weights
                        log.info("run over: serving its final weights until stopped (--run.when_done serve)")
                        desk.stay(self.facts(), lambda: self._beat(telemetry), lambda: self.stopping)
                for hook in self.hooks:
                    hook.stop()
                if telemetry is not None:
                    telemetry.stop()
                wire.close()
                ctx.destroy(linger=0)
            self.evals.finish(self.finished, should_stop=lambda: self.stopping)
        return row

    def _checkpoint_due(self, now: float, last: float) -> bool:
        return now - last >= self.cfg.run.checkpoint_interval_s and not self.run_state.writer.busy

    def align(self) -> None:
        """In a group: every rank's weights and optimizer state made rank 0's (Rank.align)."""
        if self.rank is not None:
            self.rank.align()

    def _beat(self, telemetry: Telemetry | None) -> None:
        if telemetry is not None:
            telemetry.last_beat = time.monotonic()
        self.evals.poll()
