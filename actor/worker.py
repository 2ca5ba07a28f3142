"""One actor process: join the learner, play, stream experience, follow the weights.

The actor keeps nothing that must survive it: a killed actor loses its current episode only.
It learns its whole configuration from the learner's welcome, so `--learner ADDRESS` is all it
needs to be told.
"""
from __future__ import annotations

import logging
import os
import signal
import socket
import time
import uuid

import numpy as np
import torch
import zmq

from actor.env import DoomEnv, EnvError
from actor.gameguard import GAME_ERRORS, Watchdog
from actor.policy import make_policy
from common.config import Config, ConfigError
from common.logs import Rejections
from common.sockets import connected, parse_address, recv_frames
from protos import ProtocolError, decode, encode

log = logging.getLogger("actor")

HEARTBEAT_S = 1.0
STALE_WEIGHTS_S = 1.0  # ask for a snapshot when a newer version was announced this long ago
# No credit for this long: assume it was lost and send one chunk anyway. A restarted learner
# re-welcomes us (which resets the window), so this is only a last resort.
CREDIT_TIMEOUT_S = 30.0
NEW_RUN_EXIT = 3  # the learner now runs another run: exit so the supervisor starts us afresh


class Actor:
    def __init__(self, address: str, index: int = 0, seed: int | None = None, keys=None,
                 audit_dir: str | None = None):
        self.address = address
        self.audit_dir = audit_dir  # record a digest of every transition sent (common/audit.py)
        self.audit = None
        self.keys = keys  # common.security.ClientKeys: CURVE on every socket
        self.host, _ = parse_address(address)
        self.index = index
        self.seed_override = seed
        self.actor_id = f"{socket.gethostname()}-{os.getpid()}-{uuid.uuid4().hex[:6]}"
        self.stopping = False
        self.frames = self.episodes = self.dropped = self.game_restarts = 0
        self.blocked_s = 0.0  # time spent waiting for the learner's credit (a slow learner)
        self.rejected = Rejections(log, "message")
        self.latest_version = 0
        self._announced_at = None
        self._last_request = 0.0

    # -- control channel ------------------------------------------------------------------
    def _send_control(self, kind: str, meta: dict) -> None:
        try:
            self.control.send_multipart(encode(kind, meta), zmq.NOBLOCK)
        except zmq.Again:
            self.dropped += 1  # the learner is away; heartbeats are not worth queueing

    def _hello(self) -> None:
        self._send_control("hello", {"actor_id": self.actor_id, "host": socket.gethostname(),
                                     "pid": os.getpid(), "role": "actor"})

    def _handshake(self) -> dict:
        waited, t0 = 0, time.monotonic()
        while not self.stopping:
            self._hello()
            frames = recv_frames(self.control, timeout_ms=2000)
            if frames is not None:
                try:
                    msg = decode(frames, expect=("welcome", "error"))
                except ProtocolError as e:
                    self.rejected(e.reason, str(e), "learner")
                    continue
                if msg.kind == "error":
                    raise SystemExit(f"learner refused this actor: {msg.meta['reason']}")
                return msg.meta
            waited += 1
            if waited % 5 == 1:
                log.info("waiting for the learner at %s (%.0f s) ...", self.address, time.monotonic() - t0)
        raise SystemExit(0)

    def _handle(self, frames) -> None:
        try:
            msg = decode(frames, expect=("status", "weights", "welcome", "error", "credit"))
        except ProtocolError as e:
            self.rejected(e.reason, str(e), "learner")
            return
        if msg.kind == "credit":
            self.credits = min(self.credits + msg.meta["n"], self.window)
        elif msg.kind == "welcome":
            self._rejoin(msg.meta)
        elif msg.kind == "status":
            m = msg.meta
            self.policy.epsilon = float(m["epsilon"])
            if m["stop"]:
                log.info("learner says the run is over")
                self.stopping = True
            if not m["registered"]:
                self._hello()  # the learner restarted and does not know us: introduce ourselves again
            if m["version"] > self.latest_version:
                self.latest_version = m["version"]
        elif msg.kind == "weights":
            self._load_weights(msg)

    def _rejoin(self, welcome: dict) -> None:
        """A welcome after the first: the learner restarted (and we re-registered)."""
        if welcome["run_id"] != self.run_id:
            log.warning("the learner now serves run %s (was %s): restarting this actor", welcome["run_id"], self.run_id)
            self.exit_code, self.stopping = NEW_RUN_EXIT, True
            return
        self.credits = self.window  # the learner starts our window afresh
        self.abandon_episode = True  # it never saw this episode's start: begin a new one
        if welcome["version"] < self.policy.version:
            # Resumed from a checkpoint older than the weights we hold: take its weights.
            log.info("learner resumed at weights v%d (we hold v%d)", welcome["version"], self.policy.version)
            self.policy.version = -1
        self.latest_version = welcome["version"]
        self._request_weights()

    def _load_weights(self, msg) -> None:
        m = msg.meta
        if m["net"] != self.policy.net_desc or m["algo"] != self.algo:
            self.rejected("wrong_network", f"weights for {m['net']}", "learner")
            return
        self.policy.epsilon = float(m["epsilon"])
        self.latest_version = max(self.latest_version, m["version"])
        if m["version"] <= self.policy.version:
            return
        try:
            self.policy.load(m["version"], msg.arrays)
        except ValueError as e:
            self.rejected("bad_weights", str(e), "learner")

    def _service(self, timeout_ms: int = 0) -> None:
        """Drain the control and weights sockets; ask for a snapshot if ours are stale."""
        events = dict(self.poller.poll(timeout_ms))
        if self.control in events:
            while self.control.poll(0, zmq.POLLIN):
                self._handle(self.control.recv_multipart())
        if self.weights in events:
            newest = None
            while self.weights.poll(0, zmq.POLLIN):
                newest = self.weights.recv_multipart()  # only the newest broadcast matters
            if newest is not None:
                self._handle(newest)
        now = time.monotonic()
        if self.latest_version > self.policy.version:
            self._announced_at = self._announced_at or now
            if now - self._announced_at > STALE_WEIGHTS_S and now - self._last_request > STALE_WEIGHTS_S:
                self._request_weights()
        else:
            self._announced_at = None
        if now - self._last_beat > HEARTBEAT_S:
            self._last_beat = now
            self._send_control("heartbeat", {
                "actor_id": self.actor_id, "frames": self.frames, "episodes": self.episodes,
                "version": max(self.policy.version, 0), "dropped": self.dropped, "restarts": self.game_restarts,
                "blocked_s": round(self.blocked_s, 3), "rejected": self.rejected.total})

    def _request_weights(self) -> None:
        self._last_request = time.monotonic()
        self._send_control("weights_request", {"actor_id": self.actor_id, "have_version": max(self.policy.version, 0)})

    # -- experience -------------------------------------------------------------------------
    def _send_chunk(self, meta: dict, frames: list, actions: list, rewards: list, raw: list,
                    logps: list, lstm) -> None:
        arrays = {
            "frames": np.concatenate(frames) if frames else np.zeros((0, self.env.height, self.env.width), np.uint8),
            "actions": np.asarray(actions, np.int32),
            "rewards": np.asarray(rewards, np.float32),
            "raw_rewards": np.asarray(raw, np.float32),
        }
        if lstm is not None:  # recurrent policy: what the learner needs to recompute the rollout
            arrays.update(behaviour_logp=np.asarray(logps, np.float32), lstm_h=lstm[0], lstm_c=lstm[1])
        msg = encode("experience", meta, arrays)
        # Wait for credit (the learner acknowledges each chunk it reads), then for room in the
        # socket's queue; meanwhile keep serving the control and weights sockets so heartbeats
        # and new weights still flow. At most `window` chunks are ever queued towards the
        # learner, so the data it reads is fresh.
        waited = time.monotonic()
        while self.credits <= 0 and not self.stopping:
            self._service(timeout_ms=20)
            if time.monotonic() - waited > CREDIT_TIMEOUT_S:
                log.warning("no credit from the learner for %.0f s; sending anyway", CREDIT_TIMEOUT_S)
                self.credits = 1
        self.blocked_s += time.monotonic() - waited
        self.credits -= 1
        if self.audit is not None:
            self.audit.flush()
        while not self.stopping:
            try:
                self.push.send_multipart(msg, zmq.NOBLOCK, copy=False)
                return
            except zmq.Again:
                self._service(timeout_ms=50)
        self.dropped += 1

    def _episode(self, chunk_steps: int) -> None:
        env, policy = self.env, self.policy
        episode_id = int.from_bytes(os.urandom(8), "little") >> 1
        seq, first = 0, True
        with self.watchdog:
            frames, actions, rewards, raw, logps = [env.reset()], [], [], [], []
        audit = self.audit
        if audit is not None:
            audit.discard()  # records of an abandoned episode's unsent chunk
        policy.begin_episode()  # the LSTM state lives for this episode only
        lstm = policy.state_arrays()  # the state before the chunk's first step
        score, steps, played = 0.0, 0, 0
        self.abandon_episode = False
        while not self.stopping and not self.abandon_episode:
            self._service()
            version = max(policy.version, 0)
            state = env.stack
            action, logp = policy.act(state)
            logps.append(logp)
            with self.watchdog:
                r = env.step(action)
            if audit is not None:
                audit.record(episode_id, steps, state, action, r.reward, r.terminal, r.truncated,
                             state if r.terminal else env.stack)
            steps += 1
            score += r.reward
            frames.append(r.frames)
            actions.append(action)
            rewards.append(r.reward)
            raw.append(r.raw_reward)
            done = r.terminal or r.truncated
            if done or len(actions) >= chunk_steps:
                meta = {"actor_id": self.actor_id, "episode_id": episode_id, "seq": seq, "first": first,
                        "terminal": r.terminal, "truncated": r.truncated, "n_steps": len(actions),
                        "policy_version": version, "frames_played": env.frames_played - played}
                self.frames += env.frames_played - played
                played = env.frames_played
                if done:
                    meta["episode"] = {"score": score, "raw_score": float(env.episode_raw_score),
                                       "steps": steps, "frames": env.frames_played,
                                       "kills": env.kills()}
                self._send_chunk(meta, frames, actions, rewards, raw, logps, lstm)
                seq, first = seq + 1, False
                frames, actions, rewards, raw, logps = [], [], [], [], []
                lstm = policy.state_arrays()
            if done:
                self.episodes += 1
                return

    @staticmethod
    def _read_welcome(welcome: dict):
        """The run's config, network description and ports, checked before use."""
        from common.networks import ARCHS

        cfg = Config.from_dict(welcome["config"])
        net = dict(welcome["net"])
        sizes = ("history", "height", "width", "n_actions") + (("lstm_size",) if welcome["algo"] == "a3c" else ())
        if net.get("arch") not in ARCHS or not all(type(net.get(k)) is int and 0 < net[k] < 8192 for k in sizes):
            raise ValueError(f"bad network description {net}")
        ports = {k: welcome["ports"][k] for k in ("experience", "weights")}
        if not all(type(p) is int and 0 < p < 65536 for p in ports.values()):
            raise ValueError(f"bad ports {ports}")
        if welcome["algo"] not in ("dqn", "a3c"):
            raise ValueError(f"this actor does not know algorithm {welcome['algo']!r}")
        return cfg, net, ports

    # -- main ---------------------------------------------------------------------------------
    def run(self) -> int:
        ctx = zmq.Context()
        ident = self.actor_id.encode()
        self.control = connected(ctx, zmq.DEALER, self.address, identity=ident, sndhwm=16, rcvhwm=64, curve=self.keys)
        welcome = self._handshake()
        try:
            cfg, net, ports = self._read_welcome(welcome)
        except (ConfigError, KeyError, TypeError, ValueError) as e:
            log.error("learner sent a welcome this actor cannot use: %s", e)
            return 2
        self.algo = welcome["algo"]
        self.run_id = welcome["run_id"]
        self.exit_code = 0
        self.window = self.credits = max(1, cfg.run.send_window)
        seed = self.seed_override if self.seed_override is not None else cfg.run.seed + 1000 * (self.index + 1)
        torch.manual_seed(seed)
        try:
            self.env = DoomEnv(cfg.env, seed)
        except EnvError as e:
            log.error("%s", e)
            return 2
        self.watchdog = Watchdog(cfg.run.game_timeout_s)
        spec = self.env.obs_spec()
        if (net["height"], net["width"], net["n_actions"]) != (spec.height, spec.width, spec.n_actions):
            log.error("this actor's game gives %s but the learner's network expects %s; same ViZDoom version and scenario on both?", spec, net)
            return 2
        self.policy = make_policy(self.algo, net, seed)
        self.weights = connected(ctx, zmq.SUB, f"tcp://{self.host}:{ports['weights']}", rcvhwm=4,
                                 max_bytes=256 << 20, curve=self.keys)
        self.weights.setsockopt(zmq.SUBSCRIBE, b"")
        self.push = connected(ctx, zmq.PUSH, f"tcp://{self.host}:{ports['experience']}", sndhwm=2, curve=self.keys)
        self.poller = zmq.Poller()
        self.poller.register(self.control, zmq.POLLIN)
        self.poller.register(self.weights, zmq.POLLIN)
        self._last_beat = 0.0
        self._request_weights()
        if self.audit_dir:
            from common.audit import AuditLog

            self.audit = AuditLog(self.audit_dir, self.actor_id)
        log.info("actor %s joined run %s (%s on %s)", self.actor_id, welcome["run_id"], self.algo, cfg.env.scenario)
        try:
            while not self.stopping:
                try:
                    self._episode(cfg.steps_per_chunk())
                except GAME_ERRORS as e:
                    if not self._restart_game(cfg, seed, e):
                        return 1  # the supervisor starts a fresh process
        finally:
            self.watchdog.close()
            try:
                self.env.close()
            except GAME_ERRORS:
                pass
            ctx.destroy(linger=0)
        return self.exit_code

    def _restart_game(self, cfg: Config, seed: int, error: Exception, tries: int = 5) -> bool:
        """The game crashed or hung: its episode is abandoned (the learner never stitches it
        onto another), and a new game starts."""
        self.game_restarts += 1
        log.warning("the game failed (%s: %s); starting a new one (restart %d); its episode is abandoned",
                    type(error).__name__, str(error)[:200], self.game_restarts)
        try:
            self.env.close()
        except Exception:  # noqa: BLE001 - the old engine is gone or broken either way
            pass
        for attempt in range(tries):
            try:
                self.env = DoomEnv(cfg.env, seed + 7919 * self.game_restarts + attempt)
                return True
            except (EnvError, *GAME_ERRORS) as e:
                log.error("cannot start a new game (%s); retrying", e)
                time.sleep(min(5.0, 0.5 * (attempt + 1)))
        log.error("gave up starting a game after %d tries", tries)
        return False


def worker_main(address: str, index: int, seed: int | None, pin_cpu: int | None, log_level: str = "INFO",
                keys_dir: str | None = None, audit_dir: str | None = None) -> int:
    """Entry point of one actor process."""
    from common.logs import setup_logging

    setup_logging(log_level, f"actor{index}")
    # A process group of our own, which the game engine (our child) joins: if this process is
    # killed outright, the supervisor kills the group, so no orphaned engine keeps running.
    os.setpgrp()
    if pin_cpu is not None and hasattr(os, "sched_setaffinity"):
        # One core per actor: ViZDoom and its engine otherwise bounce between cores (about
        # half the frames/s measured here). Children (the engine) inherit the mask.
        os.sched_setaffinity(0, {pin_cpu})
    torch.set_num_threads(1)
    keys = None
    if keys_dir:
        from common.security import KeysError, client_keys

        try:
            keys = client_keys(keys_dir)
        except KeysError as e:
            log.error("%s", e)
            return 2
    actor = Actor(address, index, seed, keys, audit_dir)

    def _stop(signum, frame):
        actor.stopping = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    return actor.run()
