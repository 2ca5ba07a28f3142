"""The learner's running figures (scores of the last 100 episodes, policy lags, the running
epoch's episodes) and the metrics row built from them: metrics.jsonl, TensorBoard and the
progress line. Building a row changes nothing."""
from __future__ import annotations

import collections

import numpy as np

from learner.run.progress import Rates, lag_percentiles, progress_line, show
from learner.run.rundir import MetricsWriter


class Stats:
    def __init__(self):
        self.scores: collections.deque = collections.deque(maxlen=100)
        self.raw_scores: collections.deque = collections.deque(maxlen=100)
        self.lags: collections.deque = collections.deque(maxlen=1000)
        self.epoch_episodes: list = []  # summaries of the episodes finished in the running epoch

    def chunk(self, lag: int, episodes: list) -> None:
        """One chunk read: its policy lag (weight versions between acting and learning), and the
        episodes it finished."""
        self.lags.append(max(0, lag))
        for ep in episodes:
            self.epoch_episodes.append(ep)
            self.scores.append(ep.get("score", 0.0))
            self.raw_scores.append(ep.get("raw_score", 0.0))

    def take_epoch(self) -> dict:
        """The train half of an epoch's row (thesis 5.4), and a fresh epoch."""
        eps, self.epoch_episodes = self.epoch_episodes, []

        def stat(f, key, default=0.0):
            return float(f([e.get(key, default) for e in eps])) if eps else None

        return {"train/episodes": len(eps), "train/score_mean": stat(np.mean, "score"),
                "train/score_std": stat(np.std, "score"), "train/raw_score_mean": stat(np.mean, "raw_score"),
                "train/length_mean": stat(np.mean, "steps", 0)}

    def figures(self) -> dict:
        return {"charts/score_mean": float(np.mean(self.scores)) if self.scores else None,
                "charts/raw_score_mean": float(np.mean(self.raw_scores)) if self.raw_scores else None,
                "charts/policy_lag_mean": float(np.mean(self.lags)) if self.lags else None,
                **lag_percentiles(self.lags)}


class Reporter:
    """Where each metrics row goes: metrics.jsonl, TensorBoard (through the epoch log) and the
    progress line on stderr."""

    def __init__(self, run_dir: str, epoch_log, frames: int = 0, updates: int = 0):
        self.metrics = MetricsWriter(run_dir)
        self.epoch_log = epoch_log
        self.rates = Rates(frames=frames, updates=updates)  # from where the run starts or resumes

    def rates_of(self, frames: int, updates: int) -> dict:
        r = self.rates(frames=frames, updates=updates)
        return {"charts/frames_per_s": r["frames"], "charts/updates_per_s": r["updates"]}

    def report(self, row: dict, observations: int) -> None:
        self.metrics.write(row)
        self.epoch_log.scalars(row, observations)
        show(progress_line(row))

    def close(self) -> None:
        self.metrics.close()


class MetricRow:
    """The learner's metrics row: each part of the learner names its own figures (a function
    that returns them), and the row is their union, with the rates of frames and updates since
    the run started or resumed. Every progress interval it goes to metrics.jsonl, TensorBoard,
    the progress line and the Prometheus endpoint (learner/telemetry.py)."""

    def __init__(self, run_dir: str, epoch_log, parts: list, telemetry=None):
        self.run_dir, self.epoch_log, self.parts, self.telemetry = run_dir, epoch_log, list(parts), telemetry
        self.reporter: Reporter | None = None

    def start(self, frames: int, updates: int) -> None:
        self.reporter = Reporter(self.run_dir, self.epoch_log, frames, updates)

    def build(self) -> dict:
        row = {}
        for part in self.parts:
            row.update(part())
        if self.reporter is not None:
            row.update(self.reporter.rates_of(row["charts/frames"], row["charts/updates"]))
        return row

    def report(self, observations: int) -> dict:
        row = self.build()
        if self.telemetry is not None:
            self.telemetry.publish(row)
        self.reporter.report(row, observations)
        return row

    def close(self) -> None:
        if self.reporter is not None:
            self.reporter.close()
