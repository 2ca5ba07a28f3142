"""The progress line shown while training, and rate bookkeeping."""
from __future__ import annotations

import sys
import time

import numpy as np


class Rates:
    """Per-second rates of growing counters between two calls; the first call's since the
    counters given here (those a run starts or resumes at; a counter not given: its first value)."""

    def __init__(self, **start):
        self._last, self._t = dict(start), time.monotonic()

    def __call__(self, **counters) -> dict:
        now = time.monotonic()
        dt = max(now - self._t, 1e-9)
        out = {k: (v - self._last.get(k, v)) / dt for k, v in counters.items()}
        self._last, self._t = dict(counters), now
        return out


def lag_percentiles(lags) -> dict:
    """The distribution of recent policy lags (weight versions between acting and learning)."""
    if not lags:
        return {}
    p = np.percentile(np.asarray(lags), [50, 90, 99])
    return {"offpolicy/lag_p50": float(p[0]), "offpolicy/lag_p90": float(p[1]),
            "offpolicy/lag_p99": float(p[2]), "offpolicy/lag_max": float(max(lags))}


def fmt_duration(s: float) -> str:
    s = int(s)
    return f"{s // 3600}h{s % 3600 // 60:02d}m{s % 60:02d}s" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


def progress_line(row: dict, algorithm=lambda row: []) -> str:
    """The progress line of a metrics row; algorithm(row): the algorithm's own parts of it
    (learner/algos/base.py's Algorithm.progress: DQN's replay and epsilon, A3C's entropy)."""
    score = row.get("charts/score_mean")
    score_s = "   n/a" if score is None else f"{score:6.2f}"
    parts = [f"[{fmt_duration(row['time/elapsed_s'])}] "
             f"frames {row['run/frames']:,} ({row['charts/frames_per_s']:,.0f}/s)",
             f"obs {row['run/observations']:,}/{row['run/budget']:,}",
             f"epoch {min(row.get('run/epoch', 0) + 1, row.get('run/epochs', 1))}/{row.get('run/epochs', 1)}",
             f"updates {row['run/updates']:,} ({row['charts/updates_per_s']:,.1f}/s)",
             f"episodes {row['run/episodes']:,} score(100) {score_s}"]
    parts += [*algorithm(row), f"weights v{row['run/weights_version']}", f"actors {row['actors/live']}"]
    return " | ".join(parts)


def show(line: str) -> None:
    print(line, file=sys.stderr, flush=True)
