"""An actor's games side by side (actor/game.py each): starting them, each call into one under
the watchdog (actor/gameguard.py), and replacing one that crashed or hung while the others play
on. What they play and send is the experience's (actor/experience.py)."""
from __future__ import annotations

import logging
import time

import numpy as np

from actor.env import DoomEnv, EnvError, StepResult
from actor.game import Game, game_seed
from actor.gameguard import GAME_ERRORS, Watchdog, engine_pids

log = logging.getLogger("actor")


class Games:
    """The actor's games, in order (iterate, index, len), the watchdog over their calls, and
    how many were restarted."""

    def __init__(self):
        self.all: list[Game] = []
        self.restarts = 0
        self.watchdog = None
        self.env_cfg, self.seed = None, 0

    def __iter__(self):
        return iter(self.all)

    def __len__(self) -> int:
        return len(self.all)

    def __getitem__(self, i: int) -> Game:
        return self.all[i]

    def start(self, env_cfg, seed: int, count: int, timeout_s: float) -> None:
        """Start `count` games, one by one, so that on a failure (EnvError) close() closes
        those already started."""
        self.watchdog = Watchdog(timeout_s)
        self.env_cfg, self.seed = env_cfg, seed
        for j in range(count):
            self.all.append(Game(j, *self._new_game(game_seed(seed, j))))

    def audit_to(self, audit_dir: str, actor_id: str) -> None:
        """Record a digest of every transition each game sends (common/audit.py)."""
        from common.audit import AuditLog

        for game in self.all:
            game.audit = AuditLog(audit_dir, actor_id + (f"-g{game.index}" if len(self.all) > 1 else ""))

    def reset(self, game: Game) -> np.ndarray:
        """A new episode of `game`: its first stack."""
        with self.watchdog.over(game.engines):
            return game.env.reset()

    def step(self, game: Game, action: int) -> StepResult:
        with self.watchdog.over(game.engines):
            return game.env.step(action)

    def close(self) -> None:
        if self.watchdog is not None:
            self.watchdog.close()
        for game in self.all:
            try:
                game.env.close()
            except GAME_ERRORS:
                pass

    def _new_game(self, seed: int) -> tuple:
        """A new game and the pids of its engine (the process's engines that were not there before)."""
        before = set(engine_pids())
        env = DoomEnv(self.env_cfg, seed)
        return env, sorted(set(engine_pids()) - before)

    def replace(self, game: Game, error: Exception, tries: int = 5) -> bool:
        """A game crashed or hung: its episode is abandoned (the learner never stitches it onto
        another), and a new game takes its place; the actor's other games play on. False if
        no new game could be started."""
        self.restarts += 1
        log.warning("game %d failed (%s: %s); starting a new one (restart %d); its episode is abandoned",
                    game.index, type(error).__name__, str(error)[:200], self.restarts)
        try:
            game.env.close()
        except Exception:  # noqa: BLE001 - the old engine is gone or broken either way
            pass
        game.episode_id = None
        for attempt in range(tries):
            try:
                game.env, game.engines = self._new_game(game_seed(self.seed, game.index) + 7919 * self.restarts
                                                        + attempt)
                return True
            except (EnvError, *GAME_ERRORS) as e:
                log.error("cannot start a new game (%s); retrying", e)
                time.sleep(min(5.0, 0.5 * (attempt + 1)))
        log.error("gave up starting a game after %d tries", tries)
        return False
