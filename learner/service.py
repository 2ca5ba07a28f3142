"""The learner service: one process, one loop, three sockets.

- control (ROUTER, `port`): hello -> welcome, heartbeat -> status, weights_request -> weights.
- experience (PULL, `port+1`): actors' chunks, validated, then handed to the algorithm's
  trainer (learner/trainers.py): DQN inserts them into its replay, A3C applies each as an update.
- weights (PUB, `port+2`): versioned snapshots, every `publish_interval_s`. PUB/SUB drops
  messages for slow joiners, so the status replies announce the current version and an actor
  that is behind asks for a snapshot on the control socket.

DQN's replay ratio is enforced by back-pressure: while the learner is ahead on data it stops
reading experience and returns no credits, so the actors wait (never an unbounded queue).
"""
from __future__ import annotations

import collections
import copy
import dataclasses
import json
import logging
import os
import time

import numpy as np
import torch
import zmq

from common import checkpoint, security
from common.config import Config
from common.logs import Rejections
from common.networks import to_arrays
from common.sockets import bound, recv_with_peer
from learner.background import BackgroundWriter
from learner.epochs import EVAL_SEED, EpochLog, Evaluations, write_train
from learner.policy_service import PolicyServer, ServiceThread
from learner.progress import Rates, lag_percentiles, progress_line, show
from learner.rundir import MetricsWriter
from learner.trainers import make_trainer
from protos import ProtocolError, decode, encode
from protos.experience import ObsSpec
from protos.messages import Limits

log = logging.getLogger("learner")

PUBLISHED_VERSION = "weights_version"  # file in the run directory: the last version broadcast
MAX_ACTORS = 4096  # actor table entries; the longest-silent one goes first

COUNTERS = ("frames", "observations", "episodes", "version", "anneal_start_frames", "elapsed_s", "wire_bytes",
            "epoch")


class Learner:
    def __init__(self, cfg: Config, run_dir: str, spec: ObsSpec, action_names: list, resume: bool = False):
        self.cfg, self.run_dir, self.spec = cfg, run_dir, spec
        self.action_names = action_names
        self.run_id = os.path.basename(run_dir.rstrip("/"))
        self.net = {"arch": cfg.net.arch, "history": spec.history, "height": spec.height,
                    "width": spec.width, "n_actions": spec.n_actions}
        if cfg.run.algo == "a3c":  # recurrent: rollouts carry the LSTM state, the network its size
            self.net["lstm_size"] = cfg.a3c.lstm_size
            self.spec = spec = dataclasses.replace(spec, lstm_layers=1, lstm_size=cfg.a3c.lstm_size)
        if cfg.run.torch_threads:
            torch.set_num_threads(cfg.run.torch_threads)
        self.trainer = make_trainer(cfg, self.net, spec)
        self.c = {k: 0 for k in COUNTERS}
        self.c["anneal_start_frames"] = -1
        self.rejected = Rejections(log, "message")
        self.actors: dict = {}
        self.scores: collections.deque = collections.deque(maxlen=100)
        self.raw_scores: collections.deque = collections.deque(maxlen=100)
        self.lags: collections.deque = collections.deque(maxlen=1000)
        self.epoch_episodes: list = []  # summaries of the episodes finished in the running epoch
        self.epoch_log = EpochLog(run_dir)
        self.evals = Evaluations(self.epoch_log, os.path.join(run_dir, "config.json"), cfg.run.eval_size(),
                                 cfg.run.seed + EVAL_SEED, enabled=cfg.run.evaluate)
        self.stopping = False
        self.finished = False  # the budget is spent: actors are told to leave
        self.ckpt_dir = os.path.join(run_dir, "checkpoints")
        self.writer = BackgroundWriter()  # periodic checkpoints are written off the loop
        self.policy = None  # the policy service thread, once bound
        self.auth = None  # the CURVE authenticator, with --service.keys
        if resume:
            self._restore(checkpoint.load_latest(self.ckpt_dir))
            self.evals.pending_from_disk(self.c["epoch"])
        self._weights_frames = None

    algo = property(lambda self: self.trainer.algo)  # the algorithm's networks and optimizer
    epsilon = property(lambda self: self.trainer.epsilon)

    @property
    def replay(self):
        return self.trainer.replay  # DQN only

    # -- state ------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {"algo": self.trainer.state_dict(), "counters": dict(self.c), "run_id": self.run_id,
                "net": dict(self.net), "algo_name": self.cfg.run.algo, "torch_rng": torch.get_rng_state()}

    def _restore(self, state: dict) -> None:
        if state.get("net") != self.net or state.get("algo_name") != self.cfg.run.algo:
            raise checkpoint.CheckpointError(
                f"the checkpoint holds a {state.get('algo_name')} network {state.get('net')}, but this config "
                f"builds a {self.cfg.run.algo} network {self.net}; resume without changing env/net settings")
        try:
            self.trainer.load_state_dict(state["algo"])
            for k in COUNTERS:  # a counter added since the checkpoint was written starts at its default
                self.c[k] = type(self.c[k])(state["counters"].get(k, self.c[k]))
            torch.set_rng_state(state["torch_rng"])
        except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as e:
            raise checkpoint.CheckpointError(f"checkpoint does not fit this learner: {str(e)[:300]}") from None
        self._restore_replay(state)
        # Versions published after the checkpoint was written: keep counting up from them.
        self.c["version"] = max(self.c["version"], self._read_published_version())
        log.info("resumed %s at %d observations, %d updates, weights v%d", self.run_id,
                 self.c["observations"], self.trainer.updates, self.c["version"])

    def save_checkpoint(self, final: bool = False, name: str | None = None, background: bool = False) -> str:
        """Write a checkpoint (and the replay snapshot, with --dqn.replay_snapshot). In the
        background, the loop only copies the state (a fraction of a second for a full replay)
        and a thread writes it; any earlier write is finished first, so files never interleave."""
        self.writer.wait()
        # Unique, and sorted oldest first: a new checkpoint never overwrites the one in use.
        # Epoch checkpoints (epoch_0001.pt) are kept for good.
        name = name or f"ckpt_{self.c['observations']:012d}_{self.trainer.updates:010d}_{time.time_ns() // 10**6}.pt"
        state = self.state_dict()
        arrays = None
        if self.cfg.run.algo == "dqn" and self.cfg.dqn.replay_snapshot:
            arrays = self.trainer.replay.snapshot()
        path = os.path.join(self.ckpt_dir, name)
        if not background:
            self._write_checkpoint(name, state, arrays, final)
            return path
        state = copy.deepcopy(state)  # tensors cloned: training goes on while it is written
        arrays = None if arrays is None else {k: v.copy() for k, v in arrays.items()}
        self.writer.submit(f"checkpoint {name}", lambda: self._write_checkpoint(name, state, arrays, final))
        return path

    def _write_checkpoint(self, name: str, state: dict, arrays: dict | None, final: bool) -> None:
        snapshot = None
        if arrays is not None:
            snapshot = f"replay_{name[:-3]}.npz"  # written first: a checkpoint never names a missing file
            state["replay_snapshot"] = {"file": snapshot, "sha256": checkpoint.save_arrays(self.ckpt_dir, snapshot, arrays)}
        path = checkpoint.save(self.ckpt_dir, name, state, keep=self.cfg.run.keep_checkpoints)
        if snapshot is not None:  # only the latest checkpoint's replay is kept (it is large)
            for f in os.listdir(self.ckpt_dir):
                if f.startswith("replay_") and f.endswith(".npz") and f != snapshot:
                    os.unlink(os.path.join(self.ckpt_dir, f))
        log.info("%scheckpoint %s%s", "final " if final else "", path,
                 f" with the replay memory ({int(arrays['counters'][1])} transitions)" if snapshot else "")

    def _restore_replay(self, state: dict) -> None:
        """The replay snapshot named by the checkpoint, if any and if asked for. One that is
        missing, corrupt or does not fit is reported and ignored: training then refills the
        replay, as without a snapshot."""
        if self.cfg.run.algo != "dqn" or not self.cfg.dqn.replay_snapshot:
            return
        try:
            self.trainer.replay.restore(checkpoint.replay_snapshot(self.ckpt_dir, state))
        except (checkpoint.CheckpointError, ValueError) as e:
            log.error("replay snapshot not used (%s); the replay memory starts empty", e)
            return
        log.info("replay memory restored: %d transitions", len(self.trainer.replay))

    # -- epochs (5.4) -------------------------------------------------------------------------
    def _epochs_due(self) -> None:
        while self.c["observations"] >= (self.c["epoch"] + 1) * self.cfg.run.epoch_size():
            self._end_epoch()

    def _end_epoch(self) -> None:
        """Keep the epoch's checkpoint and queue its evaluation. The train half of its row is
        written first: a restart from an earlier checkpoint ends the epoch again, and rewrites it."""
        k = self.c["epoch"] + 1
        eps = self.epoch_episodes
        figures = {"observations": self.c["observations"], "frames": self.c["frames"],
                   "updates": self.trainer.updates, "elapsed_s": self.c["elapsed_s"] + time.monotonic() - self._started,
                   "train/episodes": len(eps),
                   "train/score_mean": float(np.mean([e.get("score", 0.0) for e in eps])) if eps else None,
                   "train/score_std": float(np.std([e.get("score", 0.0) for e in eps])) if eps else None,
                   "train/raw_score_mean": float(np.mean([e.get("raw_score", 0.0) for e in eps])) if eps else None,
                   "train/length_mean": float(np.mean([e.get("steps", 0) for e in eps])) if eps else None,
                   "charts/epsilon": self.epsilon, "charts/weights_version": self.c["version"],
                   "checkpoint": os.path.join(self.ckpt_dir, f"epoch_{k:04d}.pt")}
        figures.update({key: v for key, v in self.trainer.metrics().items() if key.startswith("losses/")})
        write_train(self.epoch_log, k, figures)
        self.c["epoch"] = k
        self.save_checkpoint(name=f"epoch_{k:04d}.pt")
        self.epoch_episodes = []
        log.info("epoch %d/%d ended at %d observations (%d frames), train score %s over %d episodes", k,
                 self.cfg.run.epochs, self.c["observations"], self.c["frames"],
                 "n/a" if figures["train/score_mean"] is None else f"{figures['train/score_mean']:.2f}", len(eps))
        self.evals.add(k)  # with --run.evaluate false the row is written at once, without eval figures

    # -- schedules --------------------------------------------------------------------------
    @property
    def learning(self) -> bool:
        return self.trainer.learning(self.c)

    def _update_epsilon(self) -> None:
        self.trainer.update_schedules(self.c)

    # -- messages ---------------------------------------------------------------------------
    def _reply(self, ident: bytes, kind: str, meta: dict, arrays=None) -> None:
        try:
            self.control.send_multipart([ident] + encode(kind, meta, arrays), zmq.NOBLOCK)
        except zmq.ZMQError:
            pass  # peer gone or its queue full: it will ask again

    def _status(self, registered: bool) -> dict:
        return {"registered": registered, "version": self.c["version"], "epsilon": self.epsilon,
                "global_frames": self.c["frames"], "stop": self.finished}

    def _on_control(self, frames: list, peer_key: str | None = None) -> None:
        if len(frames) < 2:
            self.rejected("empty", "no message after the identity")
            return
        ident, body = frames[0], frames[1:]
        peer = ident[:64].decode("utf-8", "replace")
        try:
            msg = decode(body, self.limits, expect=("hello", "heartbeat", "weights_request"))
        except ProtocolError as e:
            self.rejected(e.reason, str(e), peer)
            self._reply(ident, "error", {"reason": str(e)[:500]})
            return
        m, now = msg.meta, time.monotonic()
        if msg.kind == "hello":
            if m["actor_id"].encode() != ident:
                self.rejected("bad_identity", "actor_id differs from the socket identity", peer)
                self._reply(ident, "error", {"reason": "actor_id must equal the DEALER identity"})
                return
            if m["actor_id"] not in self.actors:
                log.info("actor %s joined from %s (pid %d)", m["actor_id"], m["host"], m["pid"])
            old = self.actors.get(m["actor_id"])
            if self.auth is not None and old is not None and old.get("key") != peer_key:
                self.rejected("wrong_peer", "hello for an actor registered with another key", peer)
                self._reply(ident, "error", {"reason": "wrong_peer: this actor id belongs to another key"})
                return
            # with CURVE, the actor id is bound to the key it registered with (see _on_experience)
            self.actors[m["actor_id"]] = {"seen": now, "host": m["host"], "pid": m["pid"], "frames": 0, "version": 0,
                                          "joined": time.time(), "key": peer_key}
            if len(self.actors) > MAX_ACTORS:
                del self.actors[min(self.actors, key=lambda k: self.actors[k]["seen"])]
            self._reply(ident, "welcome", {
                "actor_id": m["actor_id"], "run_id": self.run_id, "algo": self.cfg.run.algo,
                "config": self.cfg.to_dict(), "net": self.net, "version": self.c["version"],
                "ports": {"experience": self.cfg.service.port + 1, "weights": self.cfg.service.port + 2}})
        elif msg.kind == "heartbeat":
            known = m["actor_id"] in self.actors and (self.auth is None or self.actors[m["actor_id"]].get("key") == peer_key)
            if known:
                self.actors[m["actor_id"]].update(seen=now, frames=m["frames"], version=m["version"],
                                                  restarts=m.get("restarts", 0), dropped=m["dropped"],
                                                  blocked_s=float(m.get("blocked_s", 0.0)),
                                                  rejected=m.get("rejected", 0))
            self._reply(ident, "status", self._status(known))
        elif msg.kind == "weights_request":
            if self._weights_frames is not None:
                try:
                    self.control.send_multipart([ident] + self._weights_frames, zmq.NOBLOCK, copy=False)
                except zmq.ZMQError:
                    pass

    def _credit(self, actor_id: str) -> None:
        self._reply(actor_id.encode(), "credit", {"n": 1})

    def _on_experience(self, frames: list, peer_key: str | None = None) -> None:
        self.c["wire_bytes"] += sum(len(f) for f in frames)
        msg = None
        try:
            msg = decode(frames, self.limits, expect="experience")
            if self.auth is not None:  # only the key an actor registered with may write its episodes
                owner = self.actors.get(msg.meta["actor_id"], {}).get("key")
                if owner is None or owner != peer_key:
                    raise ProtocolError("wrong_peer", f"chunk for actor {msg.meta['actor_id'][:64]} from a key "
                                        "that did not register it")
            n = self.trainer.ingest(msg, self.c)
        except ProtocolError as e:
            self.rejected(e.reason, str(e))
            if msg is not None:  # decoded, so we know whose window to reopen
                self._credit(msg.meta["actor_id"])
            return
        m = msg.meta
        self._credit(m["actor_id"])
        if m["actor_id"] in self.actors:
            self.actors[m["actor_id"]]["seen"] = time.monotonic()
        self.c["observations"] += n
        self.c["frames"] += self._frames_played(m, len(msg.arrays["frames"]))
        self.lags.append(max(0, self.c["version"] - m["policy_version"]))
        for ep in self.trainer.episodes:
            self.c["episodes"] += 1
            self.epoch_episodes.append(ep)
            self.scores.append(ep.get("score", 0.0))
            self.raw_scores.append(ep.get("raw_score", 0.0))
        self.trainer.episodes.clear()

    def _frames_played(self, m: dict, sent: int) -> int:
        """Frames the chunk's actions advanced (the time steps epsilon anneals over)."""
        env = self.cfg.env
        most = m["n_steps"] * env.action_repeat + env.history * int(m["first"])
        played = m.get("frames_played")
        return played if played is not None and sent <= played <= most else sent + int(m["terminal"])

    def live_actors(self) -> list:
        now = time.monotonic()
        return [a for a in self.actors.values() if now - a["seen"] < self.cfg.service.actor_timeout_s]

    def write_actors(self) -> None:
        """`actors.json` in the run directory: every actor the learner knows, alive or silent
        (liveness from heartbeats), for people and tools. Replaced atomically."""
        now = time.monotonic()
        table = [{"actor_id": k, "alive": now - a["seen"] < self.cfg.service.actor_timeout_s,
                  "silent_s": round(now - a["seen"], 1), **{f: a.get(f) for f in (
                      "host", "pid", "joined", "frames", "version", "restarts", "blocked_s", "dropped", "rejected")}}
                 for k, a in sorted(self.actors.items())]
        path = os.path.join(self.run_dir, "actors.json")
        try:
            with open(path + ".tmp", "w") as fh:
                json.dump({"time": time.time(), "weights_version": self.c["version"], "actors": table}, fh, indent=1)
            os.replace(path + ".tmp", path)
        except OSError as e:
            log.debug("cannot write %s: %s", path, e)

    def _read_published_version(self) -> int:
        try:
            with open(os.path.join(self.run_dir, PUBLISHED_VERSION)) as fh:
                return max(0, int(fh.read().strip() or 0))
        except (OSError, ValueError):
            return 0

    def _note_published_version(self) -> None:
        """A hint for a restarted learner (no fsync: losing it only means actors see a lower
        version once, which they handle)."""
        path = os.path.join(self.run_dir, PUBLISHED_VERSION)
        try:
            with open(path + ".tmp", "w") as fh:
                fh.write(str(self.c["version"]))
            os.replace(path + ".tmp", path)
        except OSError as e:
            log.debug("cannot note the published version: %s", e)

    def publish(self) -> None:
        self.c["version"] = max(self.c["version"] + 1, self.trainer.updates)
        self._note_published_version()
        meta = {"version": self.c["version"], "epsilon": self.epsilon, "global_frames": self.c["frames"],
                "algo": self.cfg.run.algo, "net": self.net}
        self._weights_frames = encode("weights", meta, to_arrays(self.trainer.model))
        self._published_updates = self.trainer.updates
        self.pub.send_multipart(self._weights_frames, copy=False)
        if self.policy is not None:
            self.policy.server.set_weights(self.c["version"], self.trainer.model.state_dict())

    # -- loop ---------------------------------------------------------------------------------
    def _bind(self, ctx: zmq.Context) -> None:
        s = self.cfg.service
        self.limits = Limits(max_message_bytes=s.max_message_mb << 20, max_array_bytes=s.max_message_mb << 20)
        maxb = (s.max_message_mb << 20) + (1 << 20)
        keys = None
        if s.keys:
            try:
                keys = security.server_keys(s.keys)
            except security.KeysError as e:
                raise SystemExit(str(e)) from None
            self.auth = security.authenticator(ctx, keys)
        elif not security.is_loopback(s.host) and not s.insecure:
            raise SystemExit(f"refusing to listen on {s.host} without authentication: make keys with "
                             f"`doomfleet keys OUT` and pass --service.keys OUT/learner (actors: --keys OUT/actor1), "
                             f"or pass --service.insecure true on a trusted network")
        try:
            self.control = bound(ctx, zmq.ROUTER, s.host, s.port, max_bytes=1 << 20, curve=keys)
            self.pull = bound(ctx, zmq.PULL, s.host, s.port + 1, max_bytes=maxb, rcvhwm=s.rcvhwm, curve=keys)
            self.pub = bound(ctx, zmq.PUB, s.host, s.port + 2, max_bytes=1 << 16, sndhwm=4, curve=keys)
            self.policy = None
            if s.policy_service:
                server = PolicyServer(self.cfg.env, self.cfg.run.algo, self.net, self.action_names, seed=self.cfg.run.seed)
                self.policy = ServiceThread(server, s.host, s.port + 3, ctx=ctx, curve=keys)
        except zmq.ZMQError as e:
            raise SystemExit(f"cannot listen on {s.host}:{s.port}..{s.port + 3} ({e}); is another learner "
                             f"running? pick another --service.port") from None

    def metrics_row(self, rates: Rates, started: float) -> dict:
        now = time.monotonic()
        live = self.live_actors()
        alive = self._n_live = len(live)
        # forget actors silent for long (restarted actors come back under new ids)
        for k in [k for k, a in self.actors.items() if now - a["seen"] > 10 * self.cfg.service.actor_timeout_s]:
            del self.actors[k]
        r = rates(frames=self.c["frames"], updates=self.trainer.updates)
        row = {
            "time/elapsed_s": self.c["elapsed_s"] + (now - started),
            "charts/frames": self.c["frames"], "charts/observations": self.c["observations"],
            "charts/budget": self.cfg.run.budget(), "charts/updates": self.trainer.updates,
            "charts/frames_per_s": r["frames"], "charts/updates_per_s": r["updates"],
            "charts/episodes": self.c["episodes"], "charts/epoch": self.c["epoch"],
            "charts/epochs": self.cfg.run.epochs,
            "charts/score_mean": float(np.mean(self.scores)) if self.scores else None,
            "charts/raw_score_mean": float(np.mean(self.raw_scores)) if self.raw_scores else None,
            "charts/epsilon": self.epsilon, "charts/weights_version": self.c["version"],
            "charts/actors": alive,
            "charts/actor_version_min": min((a["version"] for a in live), default=None),
            "charts/actor_version_max": max((a["version"] for a in live), default=None),
            "charts/policy_lag_mean": float(np.mean(self.lags)) if self.lags else None,
            "charts/rejected": self.rejected.total,
            "policy/rejected": self.policy.server.rejected.total if self.policy is not None else 0,
            "charts/game_restarts": sum(a.get("restarts", 0) for a in live),
            # a slow learner: what the live actors waited for credit, and what they dropped
            "actors/blocked_s": round(sum(a.get("blocked_s", 0.0) for a in live), 3),
            "actors/dropped": sum(a.get("dropped", 0) for a in live),
            "actors/rejected": sum(a.get("rejected", 0) for a in live),  # bad messages from the learner's side
            "charts/wire_bytes": self.c["wire_bytes"],
            "charts/checkpoint_failures": self.writer.failures,
        }
        row.update(lag_percentiles(self.lags))
        row.update(self.trainer.metrics())
        row.update({f"rejected/{k}": v for k, v in self.rejected.counts.items()})
        return row

    def run(self, max_seconds: float | None = None) -> dict:
        ctx = zmq.Context()
        self._bind(ctx)
        self.trainer.begin(self.c)
        self._published_updates = -1
        self._n_live = 0
        self._update_epsilon()
        self.publish()
        if self.policy is not None:
            self.policy.start()
        metrics = MetricsWriter(self.run_dir)
        poller = zmq.Poller()
        poller.register(self.control, zmq.POLLIN)
        poller.register(self.pull, zmq.POLLIN)
        rates, started = Rates(), time.monotonic()
        self._started = started
        last_pub = last_progress = last_ckpt = started
        budget = self.cfg.run.budget()
        log.info("learner %s listening on %s:%d (experience %d, weights %d)", self.run_id,
                 self.cfg.service.host, self.cfg.service.port, self.cfg.service.port + 1, self.cfg.service.port + 2)
        row = {}
        was_learning = self.learning
        try:
            while not self.stopping and self.c["observations"] < budget:
                now = time.monotonic()
                if max_seconds is not None and now - started > max_seconds:
                    break
                while self.control.poll(0, zmq.POLLIN):
                    self._on_control(*recv_with_peer(self.control))
                ingested = 0
                while ingested < 8 and self.trainer.may_ingest(self.c, self._n_live) and self.pull.poll(0, zmq.POLLIN):
                    self._on_experience(*recv_with_peer(self.pull))
                    ingested += 1
                if self.learning and not was_learning:
                    was_learning = True
                    self.trainer.begin(self.c)
                    log.info("training starts at %d observations", self.c["observations"])
                self._update_epsilon()
                trained = self.trainer.train(self.c)
                if now - last_pub >= self.cfg.run.publish_interval_s and self.trainer.updates != self._published_updates:
                    self.publish()
                    last_pub = now
                if now - last_progress >= self.cfg.run.progress_interval_s:
                    row = self.metrics_row(rates, started)
                    metrics.write(row)
                    self.epoch_log.scalars(row, self.c["observations"])
                    show(progress_line(row))
                    self.write_actors()
                    last_progress = now
                    self.evals.poll()
                if ingested:
                    self._epochs_due()
                if now - last_ckpt >= self.cfg.run.checkpoint_interval_s and not self.writer.busy:
                    self.c["elapsed_s"] += now - started
                    started = self._started = now
                    self.save_checkpoint(background=True)
                    last_ckpt = now
                if not trained and not ingested:
                    poller.poll(5)
        finally:
            self.finished = self.c["observations"] >= budget
            self.c["elapsed_s"] += time.monotonic() - started
            started = self._started = time.monotonic()
            try:
                self.save_checkpoint(final=True)
                row = self.metrics_row(rates, started)
                metrics.write(row)
                self.epoch_log.scalars(row, self.c["observations"])
                show(progress_line(row))
                metrics.close()
            finally:
                if self.finished:
                    self._farewell()
                if self.policy is not None:
                    self.policy.stop()
                if self.auth is not None:
                    self.auth.stop()
                ctx.destroy(linger=0)
            self._finish_evaluations()
        return row

    def _finish_evaluations(self) -> None:
        """The budget spent, wait for the epochs' evaluations; interrupted, abandon the running
        one (a resume starts it again)."""
        try:
            if self.finished:
                self.evals.wait(should_stop=lambda: self.stopping)
        finally:
            self.evals.stop()
            self.epoch_log.close()

    def _farewell(self, seconds: float = 1.5) -> None:
        """The run is over: answer heartbeats with stop for a moment so actors leave. (An
        interrupted learner says nothing: its actors wait for it to be resumed.)"""
        end = time.monotonic() + seconds
        while time.monotonic() < end and self.live_actors():
            if self.control.poll(100, zmq.POLLIN):
                self._on_control(*recv_with_peer(self.control))
