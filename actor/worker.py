"""One actor process: join the learner, play, stream experience, follow the weights.

The actor keeps nothing that must survive it: a killed actor loses its current episode only.
It learns what it needs from the learner's welcome (the game, its preprocessing, chunking,
send window, seed, game time-out and the network: protos/settings.py), so `--learner ADDRESS`
is all it needs to be told. The link to the learner is actor/link.py.
"""
from __future__ import annotations

import logging
import os
import socket
import time
import uuid

import numpy as np
import torch
import zmq

from actor.env import DoomEnv, EnvError
from actor.gameguard import GAME_ERRORS, Watchdog
from actor.link import NEW_RUN_EXIT, Link, read_welcome
from actor.policy import Policy
from common.config import ConfigError, EnvConfig
from common.sockets import parse_address
from common.stopping import stop_on_signals
from protos import ProtocolError, encode

log = logging.getLogger("actor")

CONFIG_EXIT = 2  # the learner's settings do not fit this actor: restarting will not help

__all__ = ["Actor", "NEW_RUN_EXIT", "CONFIG_EXIT", "worker_main"]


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
        self.frames = self.episodes = self.game_restarts = 0
        self.link = None
        self._stop_early = False

    @property
    def stopping(self) -> bool:
        return self._stop_early or (self.link is not None and self.link.stopping)

    @stopping.setter
    def stopping(self, value: bool) -> None:
        self._stop_early = value
        if self.link is not None:
            self.link.stopping = value

    def _counters(self) -> dict:
        return {"frames": self.frames, "episodes": self.episodes, "restarts": self.game_restarts}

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
        self.link.send(meta, arrays, before_send=None if self.audit is None else self.audit.flush)

    def _episode(self, chunk_steps: int) -> None:
        env, policy, link = self.env, self.policy, self.link
        episode_id = int.from_bytes(os.urandom(8), "little")  # any uint64
        seq, first = 0, True
        with self.watchdog:
            frames, actions, rewards, raw, logps = [env.reset()], [], [], [], []
        audit = self.audit
        if audit is not None:
            audit.discard()  # records of an abandoned episode's unsent chunk
        policy.begin_episode()  # the recurrent state lives for this episode only
        lstm = policy.state_arrays()  # the state before the chunk's first step
        score, steps, played = 0.0, 0, 0
        link.abandon_episode = False
        while not link.stopping and not link.abandon_episode:
            link.service()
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

    # -- main ---------------------------------------------------------------------------------
    def run(self) -> int:
        ctx = zmq.Context()
        self.link = link = Link(ctx, self.address, self.host, self.actor_id, self.keys)
        link.stopping = self._stop_early
        link.counters = self._counters
        welcome = link.handshake()
        try:
            env_cfg, settings, net, ports = read_welcome(welcome)
        except (ConfigError, ProtocolError, KeyError, TypeError, ValueError) as e:
            log.error("learner sent a welcome this actor cannot use: %s", e)
            return CONFIG_EXIT
        seed = self.seed_override if self.seed_override is not None else settings.seed + 1000 * (self.index + 1)
        torch.manual_seed(seed)
        try:
            self.env = DoomEnv(env_cfg, seed)
        except EnvError as e:
            log.error("%s", e)
            return CONFIG_EXIT
        self.watchdog = Watchdog(settings.game_timeout_s)
        spec = self.env.obs_spec()
        if (net["height"], net["width"], net["n_actions"]) != (spec.height, spec.width, spec.n_actions):
            log.error("this actor's game gives %s but the learner's network expects %s; same ViZDoom version and scenario on both?", spec, net)
            return CONFIG_EXIT
        self.policy = Policy(net, seed)
        link.connect(welcome, settings, ports, self.policy)
        if self.audit_dir:
            from common.audit import AuditLog

            self.audit = AuditLog(self.audit_dir, self.actor_id)
        log.info("actor %s joined run %s (%s on %s)", self.actor_id, welcome["run_id"], welcome["algo"],
                 env_cfg.scenario)
        try:
            while not link.stopping:
                try:
                    self._episode(settings.steps_per_message)
                except GAME_ERRORS as e:
                    if not self._restart_game(env_cfg, seed, e):
                        return 1  # the supervisor starts a fresh process
        finally:
            self.watchdog.close()
            try:
                self.env.close()
            except GAME_ERRORS:
                pass
            ctx.destroy(linger=0)
        return link.exit_code

    def _restart_game(self, env_cfg: EnvConfig, seed: int, error: Exception, tries: int = 5) -> bool:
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
                self.env = DoomEnv(env_cfg, seed + 7919 * self.game_restarts + attempt)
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
            return CONFIG_EXIT
    actor = Actor(address, index, seed, keys, audit_dir)
    stop_on_signals(lambda: setattr(actor, "stopping", True))
    return actor.run()
