"""Epochs (thesis 5.4): after each one the learner keeps that epoch's checkpoint and has its
frozen weights evaluated in a separate process (`doomfleet evaluate`), which plays its
own games and talks to no learner, so evaluation never reaches the replay memory or a gradient.

Files in the run directory:
- `epochs/epoch_0003.train.json`: the epoch's training figures, written when it ends;
- `epochs/epoch_0003.eval.json`: the evaluator's result (per-episode figures included);
- `epochs.jsonl`, `epochs.csv`: one row per epoch, train and eval figures together, appended
  once both halves exist; `tb/`: TensorBoard scalars (`charts/`, `losses/`, `train/`, `eval/`).

A learner stopped before an epoch's evaluation finished starts it again on resume
(learner/run/evaluations.py runs the evaluations).
"""
from __future__ import annotations

import csv
import json
import logging
import math
import os
import re

from common.files import write_json
from common.metric_names import Metric
from learner.run.rundir import line_start

log = logging.getLogger("learner")

EPOCH_FILE = re.compile(r"^epoch_(\d{4,})\.train\.json$")
EVAL_KEYS = ("eval/observations", "eval/episodes", "eval/frames", "eval/score_mean", "eval/score_std",
             "eval/raw_score_mean", "eval/kills_mean", "eval/deaths_mean", "eval/length_mean", "eval/items_mean",
             "eval/weapons_mean", "eval/attack_fraction", "eval/stuck_fraction")
MAX_EVAL_FILE = 64 << 20  # an evaluation result larger than this is refused unread
METRICS = (
    Metric("eval/observations", "the evaluation's size in agent steps"),
    Metric("eval/episodes", "evaluation episodes played"),
    Metric("eval/frames", "game frames they played"),
    Metric("eval/score_mean", "mean score per evaluation episode (the sum of normalized rewards)"),
    Metric("eval/score_std", "the standard deviation of the evaluation episodes' scores"),
    Metric("eval/raw_score_mean", "mean raw score (the game's own reward) per evaluation episode"),
    Metric("eval/kills_mean", "kills per evaluation episode"),
    Metric("eval/deaths_mean", "deaths per evaluation episode"),
    Metric("eval/length_mean", "evaluation episode length in agent steps"),
    Metric("eval/items_mean", "items picked up per episode (thesis 5.5)"),
    Metric("eval/weapons_mean", "weapons picked up per episode (thesis 5.5)"),
    Metric("eval/attack_fraction", "how often the agent shoots: the share of its actions that attack"),
    Metric("eval/stuck_fraction", "share of movement actions that left the position unchanged (stuck on a wall)"),
    Metric("eval/action_<button>", "how often each action is chosen (the share of the evaluation's actions)"),
)


def _finite_or_none(v):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        return None
    return v


def read_eval(path: str) -> dict:
    """The `eval/...` figures of an evaluator's output file, checked: numbers only, or ValueError."""
    if os.path.getsize(path) > MAX_EVAL_FILE:
        raise ValueError(f"{path} is larger than {MAX_EVAL_FILE >> 20} MB")
    with open(path) as fh:
        data = json.load(fh)
    summary = data.get("summary") if isinstance(data, dict) else None
    if not isinstance(summary, dict):
        raise ValueError(f"{path} holds no summary")
    out = {}
    for k, v in summary.items():
        if isinstance(k, str) and k.startswith("eval/") and len(k) < 200:
            out[k] = _finite_or_none(v)
    missing = [k for k in EVAL_KEYS if out.get(k) is None]
    if missing:
        raise ValueError(f"{path} lacks {', '.join(missing[:4])}")
    return out


class EpochLog:
    """epochs.jsonl, epochs.csv and TensorBoard events of one run directory."""

    def __init__(self, run_dir: str):
        self.run_dir = run_dir
        self.folder = os.path.join(run_dir, "epochs")
        os.makedirs(self.folder, exist_ok=True)
        self.jsonl = os.path.join(run_dir, "epochs.jsonl")
        self.csv = os.path.join(run_dir, "epochs.csv")
        self._tb = None

    def path(self, epoch: int, part: str) -> str:
        return os.path.join(self.folder, f"epoch_{epoch:04d}.{part}.json")

    def rows(self) -> list:
        return read_rows(self.jsonl)

    def tb(self):
        if self._tb is None:
            from torch.utils.tensorboard import SummaryWriter

            self._tb = SummaryWriter(os.path.join(self.run_dir, "tb"))
        return self._tb

    def scalars(self, row: dict, step: int) -> None:
        """Numeric entries of a row whose names have a section (charts/..., eval/...)."""
        w = self.tb()
        try:
            for k, v in row.items():
                if "/" in k and _finite_or_none(v) is not None:
                    w.add_scalar(k, v, step)
            w.flush()
        except OSError:  # a full disk: TensorBoard's writer keeps failing once it has, so a new one next time
            self._drop_tb()
            raise

    def _drop_tb(self) -> None:
        tb, self._tb = self._tb, None
        try:
            tb.close()
        except Exception:  # noqa: BLE001 - its writer thread died of the same error: nothing to save
            pass

    def append(self, row: dict) -> None:
        with open(self.jsonl, "a") as fh:
            fh.write(line_start(self.jsonl) + json.dumps(row) + "\n")
        header = None
        if os.path.exists(self.csv) and os.path.getsize(self.csv):
            with open(self.csv, newline="") as fh:
                header = next(csv.reader(fh), None)
        with open(self.csv, "a", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=header or list(row), extrasaction="ignore")
            if header is None:
                w.writeheader()
            w.writerow({k: ("" if v is None else v) for k, v in row.items()})
        self.scalars(row, int(row.get("observations") or row["epoch"]))  # the baseline trains nothing: by epoch

    def close(self) -> None:
        if self._tb is not None:
            try:
                self._tb.close()
            except OSError as e:  # what it still held is lost: the metrics rows keep every figure
                log.error("TensorBoard's last events could not be written (%s)", e.strerror or e)
            self._tb = None


def read_rows(path: str) -> list:
    """Rows of an epochs.jsonl; a line that does not parse (a torn write) is skipped."""
    rows = []
    try:
        with open(path) as fh:
            for line in fh:
                try:
                    row = json.loads(line)
                except ValueError:
                    continue
                if isinstance(row, dict) and isinstance(row.get("epoch"), int):
                    rows.append(row)
    except FileNotFoundError:
        pass
    return rows


def write_train(epoch_log: EpochLog, epoch: int, figures: dict) -> None:
    write_json(epoch_log.path(epoch, "train"), dict(figures, epoch=epoch))
