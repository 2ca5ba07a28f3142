"""Runs that differ only in their seed, taken together: `doomfleet report` shows such a group
as one agent, its figure per epoch the interquartile mean over the seeds with a 95%
stratified-bootstrap interval (common/intervals.py), as rliable recommends over one seed's
mean."""
from __future__ import annotations

import json
import os
import statistics
from dataclasses import dataclass

from common.intervals import Estimate, interval

# where and how a run ran, not what it learned: never what sets two runs apart
PLACES = {"run.run_root", "run.run_dir", "run.run_id", "service.port", "service.host", "service.metrics_port"}


def config(run_dir: str) -> dict:
    try:
        with open(os.path.join(run_dir, "config.json")) as fh:
            cfg = json.load(fh)
        return cfg if isinstance(cfg, dict) else {}
    except (OSError, ValueError):
        return {}


def settings(run_dir: str) -> dict:
    """The run's config as flat 'section.field' -> value (JSON text; empty if it cannot be read)."""
    return {f"{section}.{k}": json.dumps(v) for section, fields in config(run_dir).items()
            if isinstance(fields, dict) for k, v in fields.items()}


def seed_of(run_dir: str):
    run = config(run_dir).get("run")
    return run.get("seed") if isinstance(run, dict) else None


def by_settings(run_dirs: list) -> list:
    """The runs, in lists of those whose settings (where they ran aside) are the same but for
    run.seed, each list in the order given, the lists in the order of their first run."""
    groups: dict = {}
    for d in run_dirs:
        key = tuple(sorted((k, v) for k, v in settings(d).items() if k not in PLACES and k != "run.seed"))
        groups.setdefault(key, []).append(d)
    return list(groups.values())


def is_seed_group(run_dirs: list) -> bool:
    """Two or more runs of the same settings, each with a seed of its own."""
    seeds = [seed_of(d) for d in run_dirs]
    return len(run_dirs) > 1 and None not in seeds and len(set(map(json.dumps, seeds))) == len(seeds)


@dataclass
class Point:
    """One epoch of a group: where the runs were then, and the aggregate of one figure."""
    epoch: int
    decisions: float  # the median over the runs of the observations (agent decisions) at the epoch's end
    elapsed_s: float | None  # the median wall time at the epoch's end (None: the rows do not say)
    estimate: Estimate


def per_epoch(runs: list, key: str, reps: int | None = None) -> list:
    """runs: each run's epoch rows. Per epoch that at least one run evaluated (`key` a number),
    the IQM and interval over the runs that did; the runs behind each point are `estimate.runs`."""
    at: dict = {}
    for rows in runs:
        for r in rows:
            if isinstance(r.get(key), (int, float)) and isinstance(r.get("epoch"), int):
                at.setdefault(r["epoch"], []).append(r)
    points = []
    for epoch in sorted(at):
        rows = at[epoch]
        walls = [r["elapsed_s"] for r in rows if isinstance(r.get("elapsed_s"), (int, float))]
        points.append(Point(epoch, statistics.median(float(r.get("observations") or 0) for r in rows),
                            statistics.median(walls) if walls else None,
                            interval([r[key] for r in rows], **({"reps": reps} if reps else {}))))
    return points


def final(runs: list, key: str) -> Estimate | None:
    """The aggregate of each run's last evaluated epoch (runs still going count with where they are)."""
    last = [next((r[key] for r in reversed(rows) if isinstance(r.get(key), (int, float))), None) for rows in runs]
    last = [v for v in last if v is not None]
    return interval(last) if last else None
