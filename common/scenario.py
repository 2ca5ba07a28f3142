"""What a run's scenario is, read without starting the game: its .cfg, its actions, and the
observation spec they give under the config's preprocessing. The actor's game and the learner's
network are both built from this, so they agree by construction."""
from __future__ import annotations

import os
import re

import vizdoom as vzd

from common.config import EnvConfig
from protos.experience import ObsSpec

# Thesis 5.2: "attack, move left, move right, move forward, move backward, turn left, turn right".
THESIS_BUTTONS = ["ATTACK", "MOVE_LEFT", "MOVE_RIGHT", "MOVE_FORWARD", "MOVE_BACKWARD", "TURN_LEFT", "TURN_RIGHT"]


class ScenarioError(ValueError):
    """The scenario cannot be set up as configured; the message says what to fix."""


def scenario_path(scenario: str) -> str:
    path = scenario if scenario.endswith(".cfg") else os.path.join(vzd.scenarios_path, f"{scenario}.cfg")
    if not os.path.isfile(path):
        bundled = sorted(f[:-4] for f in os.listdir(vzd.scenarios_path) if f.endswith(".cfg"))
        raise ScenarioError(f"no scenario {scenario!r}: give a path to a .cfg or one of {', '.join(bundled)}")
    return path


def button_names(cfg: EnvConfig) -> list:
    """The actions: the configured buttons, else the thesis's 7 on DeathMatch, else the .cfg's own."""
    path = scenario_path(cfg.scenario)
    names = list(cfg.buttons)
    if not names and os.path.basename(path) == "deathmatch.cfg":
        names = list(THESIS_BUTTONS)
    if not names:
        game = vzd.DoomGame()
        game.load_config(path)  # reads the file only; no engine is started
        names = [str(b).split(".")[-1] for b in game.get_available_buttons()]
    unknown = [n for n in names if not hasattr(vzd.Button, n)]
    if unknown:
        raise ScenarioError(f"unknown ViZDoom button(s) {', '.join(unknown)}")
    if not names:
        raise ScenarioError(f"scenario {cfg.scenario!r} has no buttons; list some with --env.buttons")
    return names


def screen_size(cfg: EnvConfig) -> tuple[int, int]:
    """(height, width) of the screen, from the resolution's name (RES_160X120 -> (120, 160))."""
    m = re.fullmatch(r"RES_(\d+)X(\d+)", cfg.screen)
    if not m or not hasattr(vzd.ScreenResolution, cfg.screen):
        raise ScenarioError(f"unknown screen resolution {cfg.screen!r} (e.g. RES_160X120)")
    return int(m[2]), int(m[1])


def obs_spec(cfg: EnvConfig) -> ObsSpec:
    h, w = screen_size(cfg)
    if h % cfg.downsample or w % cfg.downsample:
        raise ScenarioError(f"screen {w}x{h} is not divisible by downsample factor {cfg.downsample}")
    return ObsSpec(h // cfg.downsample, w // cfg.downsample, cfg.history,
                   min(cfg.action_repeat, cfg.history), len(button_names(cfg)))
