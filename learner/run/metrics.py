"""The learner's running figures (scores of the last 100 episodes, policy lags, the running
epoch's episodes) and the metrics row built from them: metrics.jsonl, TensorBoard and the
progress line. Building a row changes nothing."""
from __future__ import annotations

import collections

import numpy as np

from common.metric_names import Metric
from learner.run.progress import Rates, lag_percentiles, progress_line, show
from learner.run.rundir import MetricsWriter


LAG = "weight versions between acting and learning, over the last 1,000 chunks read: the learner's version when it read a chunk less the version the chunk was acted with"
METRICS = (
    Metric("time/elapsed_s", "wall-clock seconds the run has trained, across restarts"),
    Metric("run/frames", "game frames the actors' steps played (a frame is --env.frame_skip tics: the thesis's time "
           "step); epsilon anneals over these", "counter", old=("charts/frames",)),
    Metric("run/observations", "agent steps received as experience (each is one observation); budgets and epochs "
           "count these", "counter", old=("charts/observations",)),
    Metric("run/budget", "the run's budget in observations (--run.total_observations, or the epochs times their "
           "size)", old=("charts/budget",)),
    Metric("run/updates", "gradient updates applied", "counter", old=("charts/updates",)),
    Metric("run/episodes", "episodes the actors finished", "counter", old=("charts/episodes",)),
    Metric("run/epoch", "epochs ended so far", old=("charts/epoch",)),
    Metric("run/epochs", "the run's epochs (--run.epochs)", old=("charts/epochs",)),
    Metric("run/weights_version", "the newest weights version published", old=("charts/weights_version",)),
    Metric("charts/frames_per_s", "game frames per second since the previous row (since the start or resume, at "
           "the first)"),
    Metric("charts/updates_per_s", "updates per second since the previous row"),
    Metric("charts/score_mean", "mean score of the last 100 training episodes: the sum of an episode's normalized "
           "rewards (--env.reward_clip, --env.reward_scale, --env.ammo_cost); null until one has finished"),
    Metric("charts/raw_score_mean", "mean raw score of the last 100 training episodes: the game's own reward"),
    Metric("charts/epsilon", "the exploration rate of the global schedule actors follow (DQN; 0 for an algorithm "
           "that does not explore by epsilon)"),
    Metric("offpolicy/lag_mean", "mean policy lag: " + LAG, old=("charts/policy_lag_mean",)),
    Metric("offpolicy/lag_p50", "the median policy lag", old=("charts/policy_lag_p50",)),
    Metric("offpolicy/lag_p90", "the 90th percentile of the policy lag", old=("charts/policy_lag_p90",)),
    Metric("offpolicy/lag_p99", "the 99th percentile of the policy lag", old=("charts/policy_lag_p99",)),
    Metric("offpolicy/lag_max", "the largest policy lag", old=("charts/policy_lag_max",)),
    Metric("train/episodes", "training episodes that ended during the epoch"),
    Metric("train/score_mean", "their mean score (the sum of normalized rewards)"),
    Metric("train/score_std", "the standard deviation of their scores"),
    Metric("train/raw_score_mean", "their mean raw score (the game's own reward)"),
    Metric("train/length_mean", "their mean length in agent steps"),
)


def run_figures(run_state, updates: int, budget: int, epochs: int, epsilon: float) -> dict:
    """The run's progress and schedules, for the metrics row."""
    c = run_state.c
    return {"time/elapsed_s": run_state.elapsed_s(), "run/frames": c.frames, "run/observations": c.observations,
            "run/budget": budget, "run/updates": updates, "run/episodes": c.episodes, "run/epoch": c.epoch,
            "run/epochs": epochs, "charts/epsilon": epsilon, "run/weights_version": c.version,
            "wire/experience_bytes": c.wire_bytes}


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
                "offpolicy/lag_mean": float(np.mean(self.lags)) if self.lags else None,
                **lag_percentiles(self.lags)}


class Reporter:
    """Where each metrics row goes: metrics.jsonl, TensorBoard (through the epoch log) and the
    progress line on stderr."""

    def __init__(self, run_dir: str, epoch_log, frames: int = 0, updates: int = 0, progress=lambda row: []):
        """progress(row): the algorithm's parts of the progress line."""
        self.metrics = MetricsWriter(run_dir)
        self.progress = progress
        self.epoch_log = epoch_log
        self.rates = Rates(frames=frames, updates=updates)  # from where the run starts or resumes

    def rates_of(self, frames: int, updates: int) -> dict:
        r = self.rates(frames=frames, updates=updates)
        return {"charts/frames_per_s": r["frames"], "charts/updates_per_s": r["updates"]}

    def report(self, row: dict, observations: int) -> None:
        self.metrics.write(row)
        self.epoch_log.scalars(row, observations)
        show(progress_line(row, self.progress))

    def close(self) -> None:
        self.metrics.close()


class MetricRow:
    """The learner's metrics row: each part of the learner names its own figures (a function
    that returns them), and the row is their union, with the rates of frames and updates since
    the run started or resumed. Every progress interval it goes to metrics.jsonl, TensorBoard,
    the progress line and the Prometheus endpoint (learner/telemetry.py)."""

    def __init__(self, run_dir: str, epoch_log, parts: list, telemetry=None, progress=lambda row: [], disk=None):
        """disk: learner/run/disk.DiskWrites, through which rows go to the run directory (a row a
        full disk refuses is lost, not the learner)."""
        self.run_dir, self.epoch_log, self.parts, self.telemetry = run_dir, epoch_log, list(parts), telemetry
        self.disk = disk
        self.progress = progress  # the algorithm's parts of the progress line
        self.reporter: Reporter | None = None

    def start(self, frames: int, updates: int) -> None:
        self.reporter = Reporter(self.run_dir, self.epoch_log, frames, updates, self.progress)

    def build(self) -> dict:
        row = {}
        for part in self.parts:
            row.update(part())
        if self.reporter is not None:
            row.update(self.reporter.rates_of(row["run/frames"], row["run/updates"]))
        return row

    def report(self, observations: int) -> dict:
        row = self.build()
        if self.telemetry is not None:
            self.telemetry.publish(row)
        if self.disk is None:
            self.reporter.report(row, observations)
        else:
            self.disk.attempt("a metrics row", lambda: self.reporter.report(row, observations))
        return row

    def close(self) -> None:
        if self.reporter is not None:
            self.reporter.close()
