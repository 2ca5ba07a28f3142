"""Epochs (thesis 5.4): after each one the learner keeps that epoch's checkpoint and has its
frozen weights evaluated in a separate process (`python -m actor.evaluate`), which plays its
own games and talks to no learner, so evaluation never reaches the replay memory or a gradient.

Files in the run directory:
- `epochs/epoch_0003.train.json`: the epoch's training figures, written when it ends;
- `epochs/epoch_0003.eval.json`: the evaluator's result (per-episode figures included);
- `epochs.jsonl`, `epochs.csv`: one row per epoch, train and eval figures together, appended
  once both halves exist; `tb/`: TensorBoard scalars (`charts/`, `losses/`, `train/`, `eval/`).

A learner stopped before an epoch's evaluation finished starts it again on resume.
"""
from __future__ import annotations

import csv
import json
import logging
import math
import os
import re
import subprocess
import sys
import time

from learner.rundir import line_start

log = logging.getLogger("learner")

EPOCH_FILE = re.compile(r"^epoch_(\d{4,})\.train\.json$")
EVAL_KEYS = ("eval/observations", "eval/episodes", "eval/frames", "eval/score_mean", "eval/score_std",
             "eval/raw_score_mean", "eval/kills_mean", "eval/deaths_mean", "eval/length_mean", "eval/items_mean",
             "eval/weapons_mean", "eval/attack_fraction", "eval/stuck_fraction")
MAX_EVAL_FILE = 64 << 20  # an evaluation result larger than this is refused unread
EVAL_SEED = 12345  # evaluation games are seeded with run.seed + this, every epoch alike


def _atomic_json(path: str, obj: dict) -> None:
    tmp = path + ".tmp"
    with open(tmp, "w") as fh:
        json.dump(obj, fh)
    os.replace(tmp, path)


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
        for k, v in row.items():
            if "/" in k and _finite_or_none(v) is not None:
                w.add_scalar(k, v, step)
        w.flush()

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
            self._tb.close()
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


class Evaluations:
    """Runs one evaluator process at a time for the epochs that ended, and turns each finished
    evaluation into the epoch's row."""

    def __init__(self, epoch_log: EpochLog, config_path: str, observations: int, seed: int, enabled: bool,
                 random_policy: bool = False):
        self.log, self.config_path = epoch_log, config_path
        self.observations, self.seed, self.enabled = observations, seed, enabled
        self.random_policy = random_policy
        self.queue: list = []  # epochs whose evaluation has not started
        self.proc = None
        self.running = None  # (epoch, started)
        self.failures = 0

    def pending_from_disk(self, last_epoch: int) -> None:
        """Epochs up to `last_epoch` (the checkpoint's) that ended but have no row yet, after a
        restart. A later epoch's train file is stale: its checkpoint never landed, and the epoch
        will end again."""
        done = {r["epoch"] for r in self.log.rows()}
        for f in sorted(os.listdir(self.log.folder)):
            m = EPOCH_FILE.match(f)
            k = int(m[1]) if m else 0
            if m and k <= last_epoch and k not in done and k not in self.queue:
                self.queue.append(k)

    def add(self, epoch: int) -> None:
        self.queue.append(epoch)

    @property
    def busy(self) -> bool:
        return bool(self.queue) or self.proc is not None

    def _start(self, epoch: int) -> None:
        train = self._train(epoch)
        out = self.log.path(epoch, "eval")
        if not self.enabled:
            self._finish(epoch, train, None)
            return
        if os.path.exists(out):  # evaluated before a restart, row not yet written
            self._finish(epoch, train, out)
            return
        cmd = [sys.executable, "-m", "actor.evaluate", "--config", self.config_path, "--observations",
               str(self.observations), "--seed", str(self.seed), "--out", out]
        ckpt = train.get("checkpoint")
        cmd += ["--random"] if self.random_policy or not ckpt else ["--checkpoint", ckpt]
        logf = open(os.path.join(self.log.folder, f"epoch_{epoch:04d}.eval.log"), "w")
        self.proc = subprocess.Popen(cmd, stdout=logf, stderr=subprocess.STDOUT)
        logf.close()
        self.running = (epoch, time.monotonic())
        log.info("epoch %d: evaluating on %d observations (%s)", epoch, self.observations,
                 "random policy" if "--random" in cmd else os.path.basename(ckpt))

    def _train(self, epoch: int) -> dict:
        try:
            with open(self.log.path(epoch, "train")) as fh:
                train = json.load(fh)
            return train if isinstance(train, dict) else {}
        except (OSError, ValueError):
            return {}

    def _finish(self, epoch: int, train: dict, eval_path: str | None) -> None:
        row = {"epoch": epoch}
        row.update({k: v for k, v in train.items() if k != "checkpoint"})
        if eval_path is not None:
            try:
                row.update(read_eval(eval_path))
            except (OSError, ValueError) as e:
                self.failures += 1
                log.error("epoch %d: evaluation result unusable (%s); the row has no eval figures", epoch, e)
        self.log.append(row)
        if row.get("eval/score_mean") is not None:
            log.info("epoch %d: eval score %.2f ± %.2f over %d episodes (%d observations), kills %.2f; "
                     "train score %s", epoch, row["eval/score_mean"], row["eval/score_std"], row["eval/episodes"],
                     row["eval/observations"], row["eval/kills_mean"], _fmt(row.get("train/score_mean")))

    def poll(self) -> None:
        """Cheap; call it often. Collects a finished evaluator and starts the next."""
        if self.proc is not None:
            rc = self.proc.poll()
            if rc is None:
                return
            epoch, started = self.running
            self.proc = self.running = None
            out = self.log.path(epoch, "eval")
            if rc != 0 or not os.path.exists(out):
                self.failures += 1
                log.error("epoch %d: the evaluator exited with %d; see %s", epoch, rc,
                          os.path.join(self.log.folder, f"epoch_{epoch:04d}.eval.log"))
                out = None
            self._finish(epoch, self._train(epoch), out)
        while self.queue and self.proc is None:
            self._start(self.queue.pop(0))

    def wait(self, should_stop=lambda: False, every_s: float = 10.0) -> None:
        """Finish every queued evaluation (the run's end), showing progress."""
        last = 0.0
        while self.busy and not should_stop():
            self.poll()
            if self.running and time.monotonic() - last >= every_s:
                epoch, started = self.running
                print(f"evaluating epoch {epoch} ({time.monotonic() - started:.0f} s; {len(self.queue)} more queued)",
                      file=sys.stderr, flush=True)
                last = time.monotonic()
            time.sleep(0.2)

    def stop(self) -> None:
        """Interrupted: the running evaluation is abandoned (resume starts it again)."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self.proc = self.running = None


def _fmt(v) -> str:
    return "n/a" if v is None else f"{v:.2f}"


def write_train(epoch_log: EpochLog, epoch: int, figures: dict) -> None:
    _atomic_json(epoch_log.path(epoch, "train"), dict(figures, epoch=epoch))


def random_baseline(cfg, run_dir: str, should_stop=lambda: False) -> int:
    """`--run.algo random`: no training; each epoch is the uniform random policy evaluated like a
    learned one, so every figure has something to compare with. Resumable like a run."""
    epoch_log = EpochLog(run_dir)
    evals = Evaluations(epoch_log, os.path.join(run_dir, "config.json"), cfg.run.eval_size(),
                        cfg.run.seed + EVAL_SEED, enabled=True, random_policy=True)
    evals.pending_from_disk(cfg.run.epochs)
    done = {r["epoch"] for r in epoch_log.rows()} | set(evals.queue)
    for k in range(1, cfg.run.epochs + 1):
        if k not in done:
            write_train(epoch_log, k, {"observations": 0, "frames": 0, "train/episodes": 0})  # nothing trains
            evals.add(k)
    evals.wait(should_stop)
    if should_stop():
        evals.stop()
    epoch_log.close()
    return 0 if not should_stop() else 130
