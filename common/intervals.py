"""Aggregates over seeds, as rliable (Agarwal et al. 2021, "Deep RL at the edge of the
statistical precipice") computes them: the interquartile mean (the mean of the middle half of
the scores, scipy's 25% trimmed mean) and a stratified-bootstrap confidence interval, the runs
resampled with replacement within each task, the interval the percentiles of the statistic
over the resamples. With the same numbers, the same number of resamples and the same seed,
these give rliable's figures (tests/common/test_intervals.py holds them side by side); numpy
alone, so `doomfleet report` needs nothing more.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

REPS = 50_000  # rliable's default number of bootstrap resamples
SIZE = 0.95  # the interval's coverage
SEED = 0  # the resampling's seed: a report shows the same interval each time it is drawn


def iqm(scores) -> float:
    """The interquartile mean of every score given (any shape): the mean of what is left when a
    quarter of them, int(n / 4), is cut from each end."""
    return float(_trimmed(np.asarray(scores, np.float64).reshape(1, -1))[0])


def _trimmed(x: np.ndarray) -> np.ndarray:
    """The 25% trimmed mean of each row of x (rows: resamples; columns: all their scores)."""
    n = x.shape[1]
    cut = int(0.25 * n)
    return np.sort(x, axis=1)[:, cut:n - cut].mean(axis=1)


@dataclass(frozen=True)
class Estimate:
    point: float  # the statistic of the scores themselves
    low: float  # the interval's ends
    high: float
    runs: int  # how many runs (seeds) per task it rests on

    def __str__(self) -> str:
        return f"{self.point:.2f} [{self.low:.2f}, {self.high:.2f}]"


def interval(scores, reps: int = REPS, size: float = SIZE, seed: int = SEED, chunk: int = 5_000) -> Estimate:
    """The IQM of `scores` (runs x tasks, or a list of runs for one task) with its stratified
    bootstrap interval of coverage `size`, over `reps` resamples drawn from a
    numpy RandomState seeded with `seed` (the stream rliable draws from numpy's global state
    after np.random.seed(seed)). One run gives an interval of no width: say so beside it."""
    x = np.asarray(scores, np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.shape[0] < 1 or x.shape[1] < 1 or not np.all(np.isfinite(x)):
        raise ValueError(f"scores must be a finite runs x tasks array, not shape {x.shape}")
    n, m = x.shape
    rng, tasks, stats = np.random.RandomState(seed), np.arange(m)[None, None, :], []
    for done in range(0, reps, chunk):  # resamples in chunks: the same stream as one at a time, in bounded memory
        k = min(chunk, reps - done)
        runs = rng.choice(n, (k, n, m), replace=True)
        stats.append(_trimmed(x[runs, tasks].reshape(k, n * m)))
    low, high = np.percentile(np.concatenate(stats), [100 * (1 - size) / 2, 100 * (1 + size) / 2])
    return Estimate(iqm(x), float(low), float(high), n)
