"""One actor process: join the learner, play, stream experience, follow the weights.

The actor keeps nothing that must survive it: a killed actor loses its current episodes only.
It may play several games side by side (`settings.games`), each its own episode stream, their
stacks stepped through one batched forward pass: on a CPU a pass over 4 stacks costs little
more than over 1, so the network's cost per decision falls about 4x. It learns what it needs
from the learner's welcome (the game, its preprocessing, chunking, send window, seed, game
time-out and the network: protos/settings.py), so `--learner ADDRESS` is all it needs to be
told.

The actor composes parts that each keep their own state: the link to the learner
(actor/link.py), the games and the watchdog over them (actor/games.py; one game and its running
episode: actor/game.py), the policy (actor/policy.py) and the experience sent from the games'
steps (actor/experience.py: chunks, their headers, Ape-X priorities). It keeps the loop that
drives them. What the process does to itself first is actor/process.py.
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

from actor.env import EnvError
from actor.exits import CONFIG_EXIT
from actor.experience import Experience
from actor.game import Game
from actor.gameguard import GAME_ERRORS
from actor.games import Games
from actor.link import Link, read_welcome
from actor.policy import Policy
from actor.process import lower_priority, stop_when_orphaned
from common.actor_metrics import write_slot
from common.config import ConfigError
from common.sockets import parse_address
from common.stopping import stop_on_signals
from protos import ProtocolError

log = logging.getLogger("actor")

__all__ = ["Actor", "worker_main"]


class Actor:
    def __init__(self, address: str, index: int = 0, seed: int | None = None, keys=None,
                 audit_dir: str | None = None):
        self.address = address
        self.audit_dir = audit_dir  # record a digest of every transition sent (common/audit.py)
        self.keys = keys  # common.security.ClientKeys: CURVE on every socket
        self.host, _ = parse_address(address)
        self.index = index
        self.seed_override = seed
        self.actor_id = f"{socket.gethostname()}-{os.getpid()}-{uuid.uuid4().hex[:6]}"
        self.link = self.policy = self.experience = None  # once the learner has welcomed us
        self.games = Games()
        self.on_word = lambda: None  # called on each message from the learner (actor/health.py)
        self.on_beat = lambda counters: None  # called with each heartbeat's counters (its /metrics)
        self._stop_early = False

    @property
    def stopping(self) -> bool:
        return self._stop_early or (self.link is not None and self.link.stopping)

    @stopping.setter
    def stopping(self, value: bool) -> None:
        self._stop_early = value
        if self.link is not None:
            self.link.stopping = value

    frames = property(lambda self: 0 if self.experience is None else self.experience.frames)
    episodes = property(lambda self: 0 if self.experience is None else self.experience.episodes)
    game_restarts = property(lambda self: self.games.restarts)

    def _counters(self) -> dict:
        return {"frames": self.frames, "episodes": self.episodes, "restarts": self.game_restarts}

    # -- playing ------------------------------------------------------------------------------
    def _begin(self, game: Game) -> None:
        """A new episode of one game (its first stack played, its recurrent state zeroed)."""
        self.experience.begin(game, self.games.reset(game))

    def _step(self, game: Game, state: np.ndarray, action: int, logp, version: int, chunk_steps: int,
              q: np.ndarray | None = None) -> None:
        """Play one decision of one game; its chunk is sent when full or when the episode ends.
        q: the Q-values of `state` (when the learner asks for priorities)."""
        r = self.games.step(game, action)
        self.experience.record(game, state, action, logp, q, r, version, chunk_steps)

    def _play(self, chunk_steps: int) -> bool:
        """Play every game side by side until the learner stops us: one batched forward pass
        decides a step of each game. A game that fails is replaced on its own (its episode
        abandoned) and the others play on; False if no new game could be started."""
        policy, link, games = self.policy, self.link, self.games
        while not link.stopping:
            if link.abandon_episode:  # the learner restarted: it never saw these episodes start
                link.abandon_episode = False
                for game in games:
                    game.episode_id = None
            for game in games:
                while game.episode_id is None and not link.stopping:
                    try:
                        self._begin(game)
                    except GAME_ERRORS as e:
                        if not games.replace(game, e):
                            return False
            link.service()
            if link.abandon_episode or link.stopping:
                continue
            version = max(policy.version, 0)
            stacks = np.stack([game.env.stack for game in games])
            actions, logps = policy.act_all(stacks)
            qs = policy.last_q
            for i, game in enumerate(games):
                # every game steps, even after another failed: the forward pass moved each
                # game's recurrent state one step on, and its chunk must say the same
                try:
                    self._step(game, stacks[i], int(actions[i]), None if logps is None else float(logps[i]),
                               version, chunk_steps, None if qs is None else qs[i])
                except GAME_ERRORS as e:
                    if not games.replace(game, e):
                        return False
                if link.abandon_episode or link.stopping:
                    break  # the rest of this step belongs to episodes the learner will not see continued
        return True

    # -- main ---------------------------------------------------------------------------------
    def run(self) -> int:
        ctx = zmq.Context()
        self.link = link = Link(ctx, self.address, self.host, self.actor_id, self.keys)
        link.stopping = self._stop_early
        link.counters = self._counters
        link.on_word = self.on_word
        link.on_beat = self.on_beat
        welcome = link.handshake()
        try:
            env_cfg, settings, net, ports = read_welcome(welcome)
        except (ConfigError, ProtocolError, KeyError, TypeError, ValueError) as e:
            log.error("learner sent a welcome this actor cannot use: %s", e)
            return CONFIG_EXIT
        if not self._set_up(env_cfg, settings, net):
            self.games.close()
            return CONFIG_EXIT
        link.connect(welcome, settings, ports, self.policy)
        if self.audit_dir:
            self.games.audit_to(self.audit_dir, self.actor_id)
        log.info("actor %s joined run %s (%s on %s, %d game%s, seed %d)", self.actor_id, welcome["run_id"],
                 welcome["algo"], env_cfg.scenario, settings.games, "s" * (settings.games > 1), self.seed)
        try:
            if not self._play(settings.steps_per_message):
                return 1  # the supervisor starts a fresh process
        finally:
            self.games.close()
            ctx.destroy(linger=0)
        return link.exit_code

    def _set_up(self, env_cfg, settings, net: dict) -> bool:
        """The games, the policy and the experience of the welcome's settings; False (the reason
        logged) if this actor cannot play them."""
        self.seed = self.seed_override if self.seed_override is not None else settings.seed_of(self.index)
        torch.manual_seed(self.seed)
        try:
            self.games.start(env_cfg, self.seed, settings.games, settings.game_timeout_s)
        except EnvError as e:
            log.error("%s", e)
            return False
        spec = self.games[0].env.obs_spec()
        if (net["height"], net["width"], net["n_actions"]) != (spec.height, spec.width, spec.n_actions):
            log.error("this actor's game gives %s but the learner's network expects %s; same ViZDoom version and scenario on both?", spec, net)
            return False
        self.policy = Policy(net, self.seed, settings.games)
        try:
            arrays = self.policy.chunk_arrays(settings.arrays)
        except ValueError as e:
            log.error("%s", e)
            return False
        self.experience = Experience(self.actor_id, self.link, self.policy, arrays, (spec.height, spec.width),
                                     settings.priority_gamma, settings.games > 1)
        return True


def worker_main(address: str, index: int, seed: int | None, pin_cpu: int | None, log_level: str = "INFO",
                keys_dir: str | None = None, audit_dir: str | None = None, nice: int = 0, heard=None,
                stats=None) -> int:
    """Entry point of one actor process. heard: the supervisor's shared array, where slot `index`
    gets the time (time.monotonic()) of each message from the learner (actor/health.py); stats:
    its shared array of the workers' heartbeat counters (common/actor_metrics.py)."""
    from common.logs import setup_logging

    setup_logging(log_level, f"actor{index}")
    # A session and process group of our own, which the game engines (our children) join: if
    # this process is killed outright, the supervisor kills the group, so no orphaned engine
    # keeps running; and a lower priority (--nice) set for the session stays in it.
    try:
        os.setsid()
    except OSError:  # already a group leader (not as the supervisor starts us)
        os.setpgrp()
    if pin_cpu is not None and hasattr(os, "sched_setaffinity"):
        # One core per actor: ViZDoom and its engine otherwise bounce between cores (about
        # half the frames/s measured here). Children (the engine) inherit the mask.
        os.sched_setaffinity(0, {pin_cpu})
    if nice:
        lower_priority(nice)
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
    if heard is not None:
        actor.on_word = lambda: heard.__setitem__(index, time.monotonic())
    if stats is not None:
        actor.on_beat = lambda counters: write_slot(stats, index, counters)
    stop_on_signals(lambda: setattr(actor, "stopping", True))
    stop_when_orphaned()
    return actor.run()
