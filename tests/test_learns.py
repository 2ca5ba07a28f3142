"""The DQN slice learns: a small run on `basic` through the whole system must beat a random
policy by a wide margin on the same evaluation seeds (the full figures: tests/bench/learn_basic.py)."""
import os
import sys

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "bench"))
from learn_basic import train_and_evaluate  # noqa: E402

pytestmark = pytest.mark.slow


def test_dqn_on_basic_beats_random_policy(tmp_path, base_port):
    r = train_and_evaluate(observations=6000, port=base_port, episodes=30, root=str(tmp_path))
    # Random play wanders until the 300-tic timeout or a lucky shot (raw score about -150);
    # a policy that learned to aim and shoot ends its episodes in a few steps (raw above 0).
    assert r["learned_raw"] > r["random_raw"] + 100, r
    assert r["learned_score"] > r["random_score"], r
    assert r["learned_steps"] < 0.6 * r["random_steps"], r
