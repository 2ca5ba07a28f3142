"""The learner's running figures on their own: scores of the last 100 episodes, policy lags,
and the train half of an epoch's row."""
import pytest

from learner.run.metrics import Stats


def test_figures_of_the_last_hundred_episodes_and_the_lags():
    s = Stats()
    assert s.figures()["charts/score_mean"] is None
    for i in range(150):
        s.chunk(lag=i % 3 - 1, episodes=[{"score": float(i), "raw_score": 2.0 * i, "steps": 10}])
    f = s.figures()
    assert f["charts/score_mean"] == pytest.approx(sum(range(50, 150)) / 100)
    assert f["charts/raw_score_mean"] == pytest.approx(2 * sum(range(50, 150)) / 100)
    assert f["charts/policy_lag_max"] == 1.0 and min(s.lags) == 0  # a negative lag counts as none


def test_an_epoch_takes_its_episodes_and_the_next_starts_empty():
    s = Stats()
    s.chunk(0, [{"score": 1.0, "raw_score": 10.0, "steps": 4}, {"score": 3.0, "raw_score": 30.0, "steps": 8}])
    half = s.take_epoch()
    assert half == {"train/episodes": 2, "train/score_mean": 2.0, "train/score_std": 1.0,
                    "train/raw_score_mean": 20.0, "train/length_mean": 6.0}
    assert s.take_epoch()["train/episodes"] == 0 and s.take_epoch()["train/score_mean"] is None
    assert s.figures()["charts/score_mean"] == 2.0  # the running mean is not reset by epochs
