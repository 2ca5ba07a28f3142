"""common/intervals.py against rliable itself: the interquartile mean and the stratified
bootstrap interval over seeds, on the same numbers with the same resampling stream."""
import numpy as np
import pytest

from common.intervals import interval, iqm


@pytest.mark.parametrize("runs,tasks", [(3, 1), (5, 1), (10, 1), (4, 3), (7, 2)])
def test_iqm_and_its_interval_are_rliables(runs, tasks):
    from rliable import library, metrics

    scores = np.random.RandomState(runs * 10 + tasks).normal(5.0, 3.0, size=(runs, tasks))
    np.random.seed(11)  # rliable draws its resamples from numpy's global state
    point, ci = library.get_interval_estimates({"agent": scores}, lambda x: np.array([metrics.aggregate_iqm(x)]),
                                               reps=4000)
    ours = interval(scores, reps=4000, seed=11)
    assert ours.point == pytest.approx(float(point["agent"][0]), abs=1e-12)
    assert (ours.low, ours.high) == pytest.approx((float(ci["agent"][0, 0]), float(ci["agent"][1, 0])), abs=1e-12)
    assert ours.low <= ours.point <= ours.high and ours.runs == runs


def test_iqm_is_the_mean_of_the_middle_half():
    assert iqm([0, 1, 2, 3, 100, -100, 4, 5]) == pytest.approx(np.mean([1, 2, 3, 4]))
    assert iqm([7.0]) == 7.0
    one = interval([3.5])
    assert (one.point, one.low, one.high, one.runs) == (3.5, 3.5, 3.5, 1)  # one seed: no width at all


@pytest.mark.parametrize("bad", [[], [[1.0, float("nan")]], [1.0, float("inf")], np.zeros((2, 2, 2))])
def test_scores_that_are_not_a_finite_table_are_refused(bad):
    with pytest.raises(ValueError, match="finite runs x tasks"):
        interval(bad)
