"""Evaluation on real ViZDoom: the observation budget, behaviour statistics, the evaluator CLI."""
import json
import subprocess
import sys

import numpy as np
import pytest

from actor.env import DoomEnv
from actor.evaluate import play, summarize
from common.config import Config, EnvConfig


class Fixed:
    """A policy that plays a fixed cycle of actions."""

    def __init__(self, *actions):
        self.actions, self.t = actions, 0

    def begin_episode(self):
        pass

    def act(self, stack):
        self.t += 1
        return self.actions[(self.t - 1) % len(self.actions)], None


@pytest.fixture
def basic():
    env = DoomEnv(EnvConfig(scenario="basic", max_episode_frames=0, frame_skip=4), seed=3)
    yield env
    env.close()


def test_an_observation_budget_plays_exactly_that_many_steps_and_drops_the_cut_episode(basic):
    episodes, played = play(basic, Fixed(0, 1), observations=30)
    assert played == 30
    # basic's 300 tics are 12 or 13 steps of 24 tics: two whole episodes, the third cut short
    assert len(episodes) == 2 and not any(e["cut"] for e in episodes)
    assert sum(e["steps"] for e in episodes) < 30


def test_moving_into_a_wall_counts_as_stuck_and_walking_back_and_forth_does_not(basic):
    left = basic.action_names.index("MOVE_LEFT")
    right = basic.action_names.index("MOVE_RIGHT")
    (wall,), _ = play(basic, Fixed(left), episodes=1)
    (free,), _ = play(basic, Fixed(left, right), episodes=1)
    assert wall["truncated"] and wall["move_steps"] == wall["steps"]  # every step moved
    assert wall["stuck_steps"] >= 3, wall  # basic's room is a few steps wide
    assert free["stuck_steps"] == 0, free


def test_summary_fractions_follow_the_actions_taken(basic):
    attack = basic.action_names.index("ATTACK")
    episodes, played = play(basic, Fixed(attack, attack, 0), episodes=2)
    s = summarize(episodes, basic.action_names, played)
    assert s["eval/episodes"] == 2 and s["eval/observations"] == played
    assert sum(s[f"eval/action_{n}"] for n in basic.action_names) == pytest.approx(1.0)
    assert s["eval/attack_fraction"] == pytest.approx(s["eval/action_ATTACK"])
    assert s["eval/attack_fraction"] == pytest.approx(2 / 3, abs=0.1)
    assert s["eval/length_mean"] == np.mean([e["steps"] for e in episodes])


def test_the_evaluator_cli_writes_a_result_file_for_the_random_baseline(tmp_path):
    cfg = Config()
    cfg.env = EnvConfig(scenario="basic", max_episode_frames=0, frame_skip=4)
    (tmp_path / "config.json").write_text(json.dumps(cfg.to_dict()))
    out = tmp_path / "eval.json"
    r = subprocess.run([sys.executable, "-m", "doomfleet", "evaluate", "--config", str(tmp_path / "config.json"),
                        "--random", "--observations", "40", "--out", str(out)], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    data = json.loads(out.read_text())
    assert data["algo"] == "random" and data["summary"]["eval/observations"] == 40
    assert len(data["episodes"]) == data["summary"]["eval/episodes"] >= 2
    bad = subprocess.run([sys.executable, "-m", "doomfleet", "evaluate", "--config", str(tmp_path / "nope.json"),
                          "--random", "--observations", "4", "--out", str(out)], capture_output=True, text=True,
                         timeout=120)
    assert bad.returncode == 2 and "evaluation failed" in bad.stderr and "Traceback" not in bad.stderr


def test_the_kill_that_ends_an_episode_is_counted():
    env = DoomEnv(EnvConfig(scenario="basic", max_episode_frames=0, frame_skip=4), seed=1)
    try:
        episodes, _ = play(env, Fixed(env.action_names.index("ATTACK")), episodes=12)
    finally:
        env.close()
    killed = [e for e in episodes if e["raw_score"] > 0]  # basic: +100 for the kill, which ends it
    assert killed, "shooting straight ahead never hit basic's monster in 12 episodes"
    assert all(e["kills"] == 1 for e in killed)
    assert all(e["kills"] == 0 for e in episodes if e["truncated"])
