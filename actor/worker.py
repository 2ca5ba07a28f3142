"""One actor process: join the learner, play, stream experience, follow the weights.

The actor keeps nothing that must survive it: a killed actor loses its current episodes only.
It may play several games side by side (`settings.games`), each its own episode stream, their
stacks stepped through one batched forward pass: on a CPU a pass over 4 stacks costs little
more than over 1, so the network's cost per decision falls about 4x. It learns what it needs
from the learner's welcome (the game, its preprocessing, chunking, send window, seed, game
time-out and the network: protos/settings.py), so `--learner ADDRESS` is all it needs to be
told. The link to the learner is actor/link.py; a game and its running episode, actor/game.py.
"""
from __future__ import annotations

import logging
import os
import signal
import socket
import threading
import time
import uuid
from multiprocessing import connection, parent_process

import numpy as np
import torch
import zmq

from actor.env import DoomEnv, EnvError
from actor.game import Game, game_seed, one_step_priorities
from actor.gameguard import GAME_ERRORS, Watchdog, engine_pids
from actor.exits import CONFIG_EXIT, NEW_RUN_EXIT
from actor.link import Link, read_welcome
from actor.policy import Policy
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
        self.frames = self.episodes = self.game_restarts = 0
        self.link = None
        self.on_word = lambda: None  # called on each message from the learner (actor/health.py)
        self.games: list = []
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
    def _send_chunk(self, game: "Game", meta: dict) -> None:
        arrays = game.chunk_arrays(self.arrays, (self.env_h, self.env_w))  # what the learner's algorithm asks for
        audit = game.audit
        self.link.send(meta, arrays, before_send=None if audit is None else audit.flush)

    def _begin(self, game: "Game") -> None:
        """A new episode of one game (its first stack played, its recurrent state zeroed)."""
        with self.watchdog.over(game.engines):
            first = game.env.reset()
        self.policy.begin_episode(game.index)
        game.begin(first, self.policy.state_arrays(game.index))  # the state before the chunk's first step

    def _step(self, game: "Game", state: np.ndarray, action: int, logp, version: int, chunk_steps: int,
              q: np.ndarray | None = None) -> None:
        """Play one decision of one game; send its chunk when full or when the episode ends.
        q: the Q-values of `state` (when the learner asks for priorities)."""
        env, audit = game.env, game.audit
        game.logps.append(logp)
        if q is not None:
            game.q_taken.append(float(q[action]))
            game.q_max.append(float(q.max()))
        with self.watchdog.over(game.engines):
            r = env.step(action)
        if audit is not None:
            audit.record(game.episode_id, game.steps, state, action, r.reward, r.terminal, r.truncated,
                         state if r.terminal else env.stack)
        game.steps += 1
        game.score += r.reward
        game.frames.append(r.frames)
        game.actions.append(action)
        game.rewards.append(r.reward)
        game.raw.append(r.raw_reward)
        done = r.terminal or r.truncated
        if done or len(game.actions) >= chunk_steps:
            meta = {"actor_id": self.actor_id, "episode_id": game.episode_id, "seq": game.seq, "first": game.seq == 0,
                    "terminal": r.terminal, "truncated": r.truncated, "n_steps": len(game.actions),
                    "policy_version": version, "frames_played": env.frames_played - game.played}
            if len(self.games) > 1:
                meta["game"] = game.index
            self.frames += env.frames_played - game.played
            game.played = env.frames_played
            if done:
                meta["episode"] = {"score": game.score, "raw_score": float(env.episode_raw_score),
                                   "steps": game.steps, "frames": env.frames_played, "kills": env.kills()}
            if q is not None:
                boot = 0.0 if r.terminal else self.policy.state_value(env.stack)
                game.priorities = one_step_priorities(game.q_taken, game.q_max, game.rewards, r.terminal, boot,
                                                      self.priority_gamma)
            self._send_chunk(game, meta)
            game.next_chunk(self.policy.state_arrays(game.index))
        if done:
            self.episodes += 1
            game.episode_id = None  # the next decision begins a new episode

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
                        if not self._restart_game(game, e):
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
                    if not self._restart_game(game, e):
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
        welcome = link.handshake()
        try:
            env_cfg, settings, net, ports = read_welcome(welcome)
        except (ConfigError, ProtocolError, KeyError, TypeError, ValueError) as e:
            log.error("learner sent a welcome this actor cannot use: %s", e)
            return CONFIG_EXIT
        seed = self.seed_override if self.seed_override is not None else settings.seed_of(self.index)
        torch.manual_seed(seed)
        self.watchdog = Watchdog(settings.game_timeout_s)
        self.env_cfg, self.seed = env_cfg, seed
        try:
            for j in range(settings.games):  # one by one, so that a failure closes those already started
                self.games.append(Game(j, *self._new_game(game_seed(seed, j))))
        except EnvError as e:
            log.error("%s", e)
            self._close_games()
            return CONFIG_EXIT
        spec = self.games[0].env.obs_spec()
        self.env_h, self.env_w = spec.height, spec.width
        if (net["height"], net["width"], net["n_actions"]) != (spec.height, spec.width, spec.n_actions):
            log.error("this actor's game gives %s but the learner's network expects %s; same ViZDoom version and scenario on both?", spec, net)
            self._close_games()
            return CONFIG_EXIT
        self.policy = Policy(net, seed, settings.games)
        try:
            self.arrays = self.policy.chunk_arrays(settings.arrays)
            self.priority_gamma = settings.priority_gamma
        except ValueError as e:
            log.error("%s", e)
            self._close_games()
            return CONFIG_EXIT
        link.connect(welcome, settings, ports, self.policy)
        if self.audit_dir:
            from common.audit import AuditLog

            for game in self.games:
                game.audit = AuditLog(self.audit_dir, self.actor_id + (f"-g{game.index}" if settings.games > 1 else ""))
        log.info("actor %s joined run %s (%s on %s, %d game%s, seed %d)", self.actor_id, welcome["run_id"],
                 welcome["algo"], env_cfg.scenario, settings.games, "s" * (settings.games > 1), seed)
        try:
            if not self._play(settings.steps_per_message):
                return 1  # the supervisor starts a fresh process
        finally:
            self._close_games()
            ctx.destroy(linger=0)
        return link.exit_code

    def _close_games(self) -> None:
        self.watchdog.close()
        for game in self.games:
            try:
                game.env.close()
            except GAME_ERRORS:
                pass

    def _new_game(self, seed: int) -> tuple:
        """A new game and the pids of its engine (the process's engines that were not there before)."""
        before = set(engine_pids())
        env = DoomEnv(self.env_cfg, seed)
        return env, sorted(set(engine_pids()) - before)

    def _restart_game(self, game: "Game", error: Exception, tries: int = 5) -> bool:
        """A game crashed or hung: its episode is abandoned (the learner never stitches it onto
        another), and a new game takes its place; the actor's other games play on."""
        self.game_restarts += 1
        log.warning("game %d failed (%s: %s); starting a new one (restart %d); its episode is abandoned",
                    game.index, type(error).__name__, str(error)[:200], self.game_restarts)
        try:
            game.env.close()
        except Exception:  # noqa: BLE001 - the old engine is gone or broken either way
            pass
        game.episode_id = None
        for attempt in range(tries):
            try:
                game.env, game.engines = self._new_game(game_seed(self.seed, game.index) + 7919 * self.game_restarts
                                                        + attempt)
                return True
            except (EnvError, *GAME_ERRORS) as e:
                log.error("cannot start a new game (%s); retrying", e)
                time.sleep(min(5.0, 0.5 * (attempt + 1)))
        log.error("gave up starting a game after %d tries", tries)
        return False


def lower_priority(nice: int) -> None:
    """Yield the CPU to processes of normal priority: this process's niceness, which the game
    engines (our children) inherit, and, where the kernel groups processes by session
    (sched_autogroup), our session's (each worker has a session of its own), since niceness
    counts only within a session there."""
    os.nice(nice)
    if os.getsid(0) != os.getpid():
        return  # a session we share with others (a shell's): leave its priority alone
    for _ in range(20):
        try:
            with open("/proc/self/autogroup", "w") as fh:
                fh.write(str(nice))
            return
        except BlockingIOError:  # the kernel takes one change every 0.1 s from an unprivileged user
            time.sleep(0.1)
        except OSError:
            return  # no autogroups here: the niceness alone does it
    log.warning("could not lower this session's priority (/proc/self/autogroup); the niceness alone applies")


def stop_when_orphaned() -> None:
    """Stop this worker as SIGTERM would once its supervisor is gone: one killed outright sends
    no signal, and a worker left playing beside a supervisor started again would double the
    host's actors. The supervisor holds the far end of a pipe whose end is this process's
    parent sentinel (through the fork server too): it reads as closed when the supervisor exits."""
    parent = parent_process()
    if parent is None:  # not started by a supervisor
        return

    def watch():
        connection.wait([parent.sentinel])
        log.warning("the actor supervisor is gone: stopping")
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=watch, name="supervisor-watch", daemon=True).start()


def worker_main(address: str, index: int, seed: int | None, pin_cpu: int | None, log_level: str = "INFO",
                keys_dir: str | None = None, audit_dir: str | None = None, nice: int = 0, heard=None) -> int:
    """Entry point of one actor process. heard: the supervisor's shared array, where slot `index`
    gets the time (time.monotonic()) of each message from the learner (actor/health.py)."""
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
    stop_on_signals(lambda: setattr(actor, "stopping", True))
    stop_when_orphaned()
    return actor.run()
