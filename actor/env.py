"""ViZDoom with the thesis's preprocessing (section 5.2): history frames, action repeat, frame
skip, sign-normalized rewards, a time limit that truncates, a random action for the first stack
(or, with `--env.first_stack pad`, the first frame repeated)."""
from __future__ import annotations

import collections
from dataclasses import dataclass

import numpy as np
import vizdoom as vzd

from common.config import EnvConfig
from common.preprocess import FramePreprocessor
from common.scenario import THESIS_BUTTONS, ScenarioError, button_names, obs_spec, scenario_path
from protos.experience import ObsSpec

# One weapon slot per ammunition type (slots sharing a type report the same count): bullets
# (2, pistol; 4, chaingun), shells (3), rockets (5), cells (6; 7, BFG).
AMMO = (vzd.GameVariable.AMMO2, vzd.GameVariable.AMMO3, vzd.GameVariable.AMMO5, vzd.GameVariable.AMMO6)

EnvError = ScenarioError  # the game cannot be set up as configured

__all__ = ["DoomEnv", "EnvError", "StepResult", "THESIS_BUTTONS"]

@dataclass
class StepResult:
    frames: np.ndarray  # (k, h, w) uint8, the newest frames this step produced (k = 0 at a terminal)
    reward: float  # normalized (reward_clip) sum over the repeated frames
    raw_reward: float
    terminal: bool
    truncated: bool


EVAL_SEEDS = 2**30  # the engine's seeds: a training game's below, an evaluation's at or above (ViZDoom's are < 2**31)


def engine_seed(seed: int, evaluation: bool = False) -> int:
    """The seed ViZDoom is given for a game of seed `seed`: an evaluation never replays a game
    some actor trained on, whatever the two seeds (tune on some seeds, report on others)."""
    return (EVAL_SEEDS if evaluation else 0) + seed % EVAL_SEEDS


class DoomEnv:
    def __init__(self, cfg: EnvConfig, seed: int = 0, evaluation: bool = False):
        """evaluation: an evaluation's game (its engine seeds apart from every training game's)."""
        self.cfg = cfg
        self.spec = obs_spec(cfg)  # checks the screen, buttons and downsampling first
        game = vzd.DoomGame()
        game.load_config(scenario_path(cfg.scenario))
        game.set_window_visible(False)
        game.set_sound_enabled(False)
        game.set_screen_resolution(getattr(vzd.ScreenResolution, cfg.screen))
        engine_gray = cfg.grayscale == "engine"
        # planar RGB is the cheapest layout to average; GRAY8 leaves only the down-sampling
        game.set_screen_format(vzd.ScreenFormat.GRAY8 if engine_gray else vzd.ScreenFormat.CRCGCB)
        game.set_available_buttons([getattr(vzd.Button, n) for n in button_names(cfg)])
        # The time limit is enforced here, not by ViZDoom: at ViZDoom's own timeout the game
        # ends without a final screen, and a truncated step needs its next state.
        own_timeout = game.get_episode_timeout()
        game.set_episode_timeout(0)
        self.limit_tics = cfg.max_episode_frames * cfg.frame_skip if cfg.max_episode_frames else own_timeout
        game.set_seed(engine_seed(seed, evaluation))
        game.init()
        self.game = game
        self.action_names = [str(b).split(".")[-1] for b in game.get_available_buttons()]
        self.n_actions = len(self.action_names)
        self._buttons = np.eye(self.n_actions, dtype=np.float64).tolist()
        self.frames_per_step = min(cfg.action_repeat, cfg.history)
        self._pre = FramePreprocessor(cfg.downsample, cfg.delta_frames, planar=True, gray=engine_gray)
        self._stack: collections.deque = collections.deque(maxlen=cfg.history)
        self._rng = np.random.default_rng([seed, 1])  # a stream apart from the policy's (seeded with seed alone)
        self._tics = 0
        self.height, self.width = self._pre(self._screen()).shape
        self._pre.reset()
        if (self.height, self.width, self.n_actions) != (self.spec.height, self.spec.width, self.spec.n_actions):
            raise EnvError(f"the game gives {self.height}x{self.width} frames and {self.n_actions} actions, "
                           f"expected {self.spec}")
        self.episode_raw_score = 0.0
        self._ammo = 0.0  # rounds held at the last step (reset sets it)
        self.keep_screens = False  # keep each step's raw screens in .screens (recording)
        self.screens: list = []

    def obs_spec(self) -> ObsSpec:
        return self.spec

    @property
    def stack(self) -> np.ndarray:
        """The current observation: (history, h, w) uint8."""
        return np.stack(self._stack)

    def _screen(self) -> np.ndarray:
        return self.game.get_state().screen_buffer

    def _frames(self, screens: list) -> np.ndarray:
        """Preprocess a step's screens in one call and push them onto the stack."""
        if self.keep_screens:
            self.screens = screens
        frames = self._pre(np.stack(screens))
        self._stack.extend(frames)
        return frames

    @property
    def frames_played(self) -> int:
        """Frames this episode's actions advanced (frame_skip tics each)."""
        return self._tics // self.cfg.frame_skip

    def _ammo_total(self) -> float:
        """Rounds of every ammunition type the player holds (read only with --env.ammo_cost)."""
        if not self.cfg.ammo_cost:
            return 0.0
        return sum(self.game.get_game_variable(v) for v in AMMO)

    def _ammo_spent(self) -> float:
        """Rounds spent since the last call; a pickup (the total going up) spends nothing."""
        ammo = self._ammo_total()
        spent, self._ammo = max(0.0, self._ammo - ammo), ammo
        return spent

    def _act(self, action: int) -> float:
        self._tics += self.cfg.frame_skip
        return self.game.make_action(self._buttons[action], self.cfg.frame_skip)

    def _begin(self, screens: list) -> np.ndarray:
        """The episode's first stack; ammunition spent filling it is not the agent's to pay."""
        self._ammo = self._ammo_total()
        return self._frames(screens)

    def reset(self) -> np.ndarray:
        """Start an episode; returns its first stack, collected with one random action (5.2),
        or the first screen `history` times (first_stack pad: no tic is played)."""
        while True:
            self.game.new_episode()
            self._pre.reset()
            self._stack.clear()
            self._tics = 0
            self.episode_raw_score = 0.0
            action = int(self._rng.integers(self.n_actions))
            screens = [self._screen()]  # the screen at the episode's start
            if self.cfg.first_stack == "pad":
                return self._begin(screens * self.cfg.history)
            while len(screens) < self.cfg.history and not self.game.is_episode_finished():
                self.episode_raw_score += self._act(action)
                if not self.game.is_episode_finished():
                    screens.append(self._screen())
            if len(screens) == self.cfg.history:
                return self._begin(screens)
            # The episode ended inside its first stack: nothing to learn from, start again.

    def step(self, action: int) -> StepResult:
        raw, screens, terminal = 0.0, [], False
        for _ in range(self.cfg.action_repeat):
            raw += self._act(action)
            if self.game.is_episode_finished():
                terminal = True
                break
            screens.append(self._screen())
        self.episode_raw_score += raw
        truncated = not terminal and bool(self.limit_tics) and self._tics >= self.limit_tics
        reward = (float(np.sign(raw)) if self.cfg.reward_clip == "sign" else raw) * self.cfg.reward_scale
        if self.cfg.ammo_cost:  # the game's counters stay readable after its end
            reward -= self.cfg.ammo_cost * self._ammo_spent()
        if terminal:  # the game is over: no next state, and the screens of this step don't matter
            out = np.zeros((0, self.height, self.width), np.uint8)
            if self.keep_screens:
                self.screens = screens
        else:
            out = self._frames(screens)[-self.frames_per_step:]
        return StepResult(out, reward, raw, terminal, truncated)

    def kills(self) -> float:
        try:
            return float(self.game.get_game_variable(vzd.GameVariable.KILLCOUNT))
        except Exception:
            return 0.0

    def close(self) -> None:
        self.game.close()
