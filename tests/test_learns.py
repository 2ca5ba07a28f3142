"""Both algorithms learn: small runs through the whole system must beat a random policy by a
wide margin on the same evaluation seeds: DQN on `basic`, LSTM-A3C on `defend_the_center`
(the full figures: tests/bench/learn_basic.py and tests/bench/learn_a3c.py)."""
import os
import sys

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "bench"))
import learn_a3c  # noqa: E402
from learn_basic import train_and_evaluate  # noqa: E402

pytestmark = pytest.mark.slow


def test_dqn_on_basic_beats_random_policy(tmp_path, base_port):
    # batch 32 instead of the thesis's 64: updates bind this run, and they take 40% less time
    r = train_and_evaluate(observations=6000, port=base_port, episodes=30, root=str(tmp_path), batch_size=32)
    # Random play wanders until the 300-tic timeout or a lucky shot (raw score about -150);
    # a policy that learned to aim and shoot ends its episodes in a few steps (raw above 0).
    assert r["learned_raw"] > r["random_raw"] + 100, r
    assert r["learned_score"] > r["random_score"], r
    assert r["learned_steps"] < 0.6 * r["random_steps"], r


def test_a3c_on_defend_the_center_beats_random_policy(tmp_path, base_port):
    r = learn_a3c.train_and_evaluate(observations=30000, port=base_port, workers=4, episodes=30,
                                     root=str(tmp_path), lr=1e-3, extra=("--a3c.batch_rollouts", "8"))
    # Random play kills about 1.9 monsters before it dies (score about 0.45); the benchmark's
    # run of this size reached 3.9 kills (score 2.4), but a run this short swings: one CI run
    # of six ended at 2.5 kills. Half a kill and half a point above random over 30 episodes
    # each is still more than two standard errors beyond what random play reaches.
    assert r["learned_kills"] > r["random_kills"] + 0.5, r
    assert r["learned_score"] > r["random_score"] + 0.5, r
