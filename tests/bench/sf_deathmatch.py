"""Sample Factory on the thesis's DeathMatch, for tests/bench/race.py. Run by a Python that has
sample-factory (never imported by doomfleet):

    SF_PYTHON tests/bench/sf_deathmatch.py train --kills-log K.jsonl --train_dir D --experiment race ...
    SF_PYTHON tests/bench/sf_deathmatch.py enjoy --kills-log K.jsonl --train_dir D --experiment race \\
        --no_render --max_num_episodes 30

Its own environment spec, `doom_thesis_deathmatch`: ViZDoom's deathmatch.cfg and deathmatch.wad
(the thesis's scenario) with the thesis's 7 buttons, and the game's own reward, unscaled (it
pays by monster, not one a kill). Sample Factory's Discrete action spaces always add a no-op as
action 0: its agent has the 7 actions and doing nothing. Everything else is Sample Factory's
defaults for ViZDoom (APPO, 128x72 RGB, its encoder and GRU, frame skip 4). Every episode that
ends, in training or in `enjoy`, appends {"kills", "reward", "tics", "mode", "t"} to --kills-log:
the kills are the game's KILLCOUNT, the figure race.py compares with doomfleet's evaluation.
"""
from __future__ import annotations

import functools
import json
import os
import sys
import tempfile
import time

import gymnasium as gym

THESIS_BUTTONS = ["ATTACK", "MOVE_LEFT", "MOVE_RIGHT", "MOVE_FORWARD", "MOVE_BACKWARD", "TURN_LEFT", "TURN_RIGHT"]
ENV = "doom_thesis_deathmatch"


def thesis_cfg(folder: str) -> str:
    """deathmatch.cfg in `folder`, beside a link to its wad, with the thesis's buttons, each
    { ... } list on one line (Sample Factory reads available_game_variables only so: KILLCOUNT)."""
    import re

    import vizdoom

    with open(os.path.join(vizdoom.scenarios_path, "deathmatch.cfg")) as fh:
        text = re.sub(r"#[^\n]*", "", fh.read())
    text = re.sub(r"=\s*\{([^}]*)\}", lambda m: "= { " + " ".join(m[1].split()) + " }", text)
    settings = dict(line.split("=", 1) for line in text.splitlines() if "=" in line)
    settings = {k.strip(): v.strip() for k, v in settings.items()}
    settings["available_buttons"] = "{ " + " ".join(THESIS_BUTTONS) + " }"
    os.symlink(os.path.join(vizdoom.scenarios_path, "deathmatch.wad"), os.path.join(folder, "deathmatch.wad"))
    settings["doom_scenario_path"] = "deathmatch.wad"  # ViZDoom reads it from the cfg's folder
    path = os.path.join(folder, "thesis_deathmatch.cfg")
    with open(path, "w") as fh:
        fh.writelines(f"{k} = {v}\n" for k, v in settings.items())
    return path


def trust_own_checkpoints() -> None:
    """Sample Factory 2.1.1's enjoy loads its checkpoint with torch.load, whose weights_only
    default (torch >= 2.6) refuses the numpy scalars it saved: allow those (the checkpoint is the
    one this race just trained)."""
    import numpy as np
    import torch

    torch.serialization.add_safe_globals([np.core.multiarray.scalar, np.dtype, type(np.dtype(np.float64)),
                                          type(np.dtype(np.float32)), type(np.dtype(np.int64))])


class KillsLog(gym.Wrapper):
    """Appends each finished episode's kills (KILLCOUNT) and reward to log_path (module-level:
    Sample Factory pickles its environment spec into the processes it spawns)."""

    def __init__(self, env, log_path: str, mode: str):
        super().__init__(env)
        self.log_path, self.mode = log_path, mode
        self.ret, self.frames = 0.0, 0

    def reset(self, **kwargs):
        self.ret, self.frames = 0.0, 0
        return self.env.reset(**kwargs)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.ret += float(reward)
        self.frames += int(info.get("num_frames", 1))
        if terminated or truncated:
            line = json.dumps({"kills": info.get("KILLCOUNT"), "reward": self.ret, "tics": self.frames,
                               "mode": self.mode, "t": time.time()}) + "\n"
            with open(self.log_path, "a") as fh:  # one short write per episode: whole lines from every worker
                fh.write(line)
        return obs, reward, terminated, truncated, info


def main() -> int:
    from gymnasium.spaces import Discrete
    from sample_factory.cfg.arguments import parse_full_cfg, parse_sf_args
    from sample_factory.envs.env_utils import register_env
    from sf_examples.vizdoom.doom.doom_params import add_doom_env_args, add_doom_env_eval_args, doom_override_defaults
    from sf_examples.vizdoom.doom.doom_utils import DoomSpec, make_doom_env_from_spec
    from sf_examples.vizdoom.train_vizdoom import register_vizdoom_components

    mode, argv = sys.argv[1], sys.argv[2:]
    i = argv.index("--kills-log")
    kills_log, argv = argv[i + 1], argv[:i] + argv[i + 2:]
    register_vizdoom_components()
    spec = DoomSpec(ENV, thesis_cfg(tempfile.mkdtemp(prefix="sf-dm-")), Discrete(1 + len(THESIS_BUTTONS)), 1.0,
                    extra_wrappers=[(KillsLog, {"log_path": os.path.abspath(kills_log), "mode": mode})])
    register_env(ENV, functools.partial(make_doom_env_from_spec, spec))
    evaluation = mode == "enjoy"
    parser, _ = parse_sf_args(argv=["--env", ENV, *argv], evaluation=evaluation)
    add_doom_env_args(parser)
    if evaluation:
        add_doom_env_eval_args(parser)
    doom_override_defaults(parser)
    cfg = parse_full_cfg(parser, ["--env", ENV, *argv])
    if evaluation:
        from sample_factory.enjoy import enjoy

        trust_own_checkpoints()
        return enjoy(cfg)[0]
    from sample_factory.train import run_rl

    return run_rl(cfg)


if __name__ == "__main__":
    sys.exit(main())
