"""The learner's running figures on their own: scores of the last 100 episodes, policy lags,
and the train half of an epoch's row."""
import pytest

from learner.run.metrics import Stats
from learner.run.progress import Rates


def test_figures_of_the_last_hundred_episodes_and_the_lags():
    s = Stats()
    assert s.figures()["charts/score_mean"] is None
    for i in range(150):
        s.chunk(lag=i % 3 - 1, episodes=[{"score": float(i), "raw_score": 2.0 * i, "steps": 10}])
    f = s.figures()
    assert f["charts/score_mean"] == pytest.approx(sum(range(50, 150)) / 100)
    assert f["charts/raw_score_mean"] == pytest.approx(2 * sum(range(50, 150)) / 100)
    assert f["offpolicy/lag_max"] == 1.0 and min(s.lags) == 0  # a negative lag counts as none


def test_an_epoch_takes_its_episodes_and_the_next_starts_empty():
    s = Stats()
    s.chunk(0, [{"score": 1.0, "raw_score": 10.0, "steps": 4}, {"score": 3.0, "raw_score": 30.0, "steps": 8}])
    half = s.take_epoch()
    assert half == {"train/episodes": 2, "train/score_mean": 2.0, "train/score_std": 1.0,
                    "train/raw_score_mean": 20.0, "train/length_mean": 6.0}
    assert s.take_epoch()["train/episodes"] == 0 and s.take_epoch()["train/score_mean"] is None
    assert s.figures()["charts/score_mean"] == 2.0  # the running mean is not reset by epochs


def test_the_first_rates_count_from_where_the_run_started_or_resumed():
    # `ref` grows by as much as the counter beside it, over the same interval: their rates are
    # compared, not a rate and the clock
    rates = Rates(frames=1000, ref=0)  # a run resumed at 1,000 frames
    r = rates(frames=1100, updates=7, ref=100)
    assert r["frames"] == r["ref"] > 0  # the 100 frames played since, not 0 nor 1,100
    assert r["updates"] == 0  # a counter not given at the start: its first value is where it starts
    r = rates(frames=1150, updates=12, ref=105)
    assert r["updates"] == r["ref"] > 0  # the 5 updates since the last call
