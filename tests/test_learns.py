"""Both algorithms learn: small runs through the whole system must beat a random policy by a
wide margin on the same evaluation seeds: DQN with the `basic` preset (configs/basic.toml) plays
basic well, LSTM-A3C on `defend_the_center` beats random (the full figures: tests/bench/race.py
and tests/bench/learn_a3c.py)."""
import os
import sys

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "bench"))
from learning import train_then_evaluate  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

pytestmark = pytest.mark.slow


def test_dqn_with_the_basic_preset_plays_basic_well(tmp_path, base_port):
    """configs/basic.toml as a user runs it (2 actors, its 30,000 decisions), then 50
    evaluation episodes of the final weights at the preset's evaluation epsilon."""
    root = str(tmp_path)
    flags = ["--config", os.path.join(ROOT, "configs", "basic.toml"), "--run.evaluate", "false",
             "--run.run_root", root, "--service.port", str(base_port), "--workers", "2",
             "--run.progress_interval_s", "5"]
    r = train_then_evaluate(flags, root, episodes=50)
    # Random play wanders until the 300-tic time-out or a lucky shot (raw about -280 here); the
    # race's runs of this preset evaluated at 77-79 (a kill in about 20 tics, few missed shots).
    assert r["learned_raw"] >= 70, r
    assert r["learned_steps"] < 0.2 * r["random_steps"], r


def test_a3c_with_the_defend_the_center_preset_beats_random_policy(tmp_path, base_port):
    """configs/defend_the_center.toml (LSTM-A3C/V-trace) with 4 actors for 30,000 decisions."""
    root = str(tmp_path)
    flags = ["--config", os.path.join(ROOT, "configs", "defend_the_center.toml"), "--run.evaluate", "false",
             "--run.total_observations", "30000", "--run.run_root", root, "--service.port", str(base_port),
             "--workers", "4", "--run.progress_interval_s", "5"]
    r = train_then_evaluate(flags, root, episodes=30)
    # Random play kills about 1.9 monsters before it dies (score about 0.45). Half a kill and
    # half a point above random over 30 episodes each is more than two standard errors beyond
    # what random play reaches.
    assert r["learned_kills"] > r["random_kills"] + 0.5, r
    assert r["learned_score"] > r["random_score"] + 0.5, r
