"""Both algorithms learn: small runs through the whole system must beat a random policy by a
wide margin on the same evaluation seeds: DQN and LSTM-A3C with the `basic` preset
(configs/basic.toml) each play basic well (the full figures: tests/bench/race.py)."""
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
    # Random play wanders until the 300-tic time-out or a lucky shot (raw about -280 here). The
    # race's runs of this preset evaluated at 77-79 (a kill in about 20 tics, few missed shots),
    # CI's at 66.7-79: actors and learner race each other, so no two runs make the same updates.
    # The bar is a policy that kills nearly every time, and soon (the steps, below).
    assert r["learned_raw"] >= 50, r
    assert r["learned_steps"] < 0.2 * r["random_steps"], r


def test_a3c_with_the_basic_preset_plays_basic_well(tmp_path, base_port):
    """configs/basic.toml's LSTM-A3C/V-trace with normalized inputs (2 actors of 4 games, 90,000
    decisions, about 70 s here), then 50 evaluation episodes sampling the final policy."""
    root = str(tmp_path)
    flags = ["--config", os.path.join(ROOT, "configs", "basic.toml"), "--run.algo", "a3c", "--run.evaluate", "false",
             "--run.total_observations", "90000", "--run.run_root", root, "--service.port", str(base_port),
             "--workers", "2", "--run.progress_interval_s", "5"]
    r = train_then_evaluate(flags, root, episodes=50)
    # Without --a3c.normalize_input this stayed at random's level (about -150 to -280). In the
    # races it scored 70 after 48,000-58,000 decisions and evaluated at 80-81 after 300 s.
    assert r["learned_raw"] >= 70, r
    assert r["learned_steps"] < 0.2 * r["random_steps"], r
