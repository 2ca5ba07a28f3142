"""The evaluations of epochs (thesis 5.4): one evaluator process at a time plays the frozen
weights of each epoch that ended, with its own games, and talks to no learner; each finished
evaluation turns into the epoch's row (learner/run/epochs.py).

The evaluator is the public command `doomfleet evaluate` (actor/evaluate.py), started as a
process: the learner imports nothing of the actor.
"""
from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
import time

from common.config import EVAL_SEED
from learner.run.epochs import EPOCH_FILE, EpochLog, read_eval, write_train

log = logging.getLogger("learner")

EVALUATE = (sys.executable, "-m", "doomfleet", "evaluate")  # the command, before its options


class Evaluations:
    """Runs one evaluator process at a time for the epochs that ended, and turns each finished
    evaluation into the epoch's row."""

    def __init__(self, epoch_log: EpochLog, config_path: str, observations: int, seed: int, enabled: bool,
                 random_policy: bool = False, command: tuple = EVALUATE, epsilon: float | None = None,
                 disk=None):
        """epsilon: an epsilon-greedy head's exploration while evaluated (the algorithm's;
        None: the evaluator's default); disk: learner/run/disk.DiskWrites, through which the
        epochs' rows are written (one a full disk refuses is lost, said and counted)."""
        self.disk = disk
        self.log, self.config_path, self.command = epoch_log, config_path, list(command)
        self.observations, self.seed, self.enabled, self.epsilon = observations, seed, enabled, epsilon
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
        cmd = self.command + ["--config", self.config_path, "--observations", str(self.observations),
                              "--seed", str(self.seed), "--out", out]
        if self.epsilon is not None:
            cmd += ["--epsilon", str(self.epsilon)]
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
        if self.disk is None:
            self.log.append(row)
        else:
            self.disk.attempt(f"epoch {epoch}'s row", lambda: self.log.append(row))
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

    def finish(self, wait: bool, should_stop=lambda: False) -> None:
        """The learner's end: with the budget spent (wait), finish the queued evaluations; stopped
        before, abandon the running one (a resume starts it again). Then close the epoch log."""
        try:
            if wait:
                self.wait(should_stop)
        finally:
            self.stop()
            self.log.close()

    def stop(self) -> None:
        """Interrupted: the running evaluation is abandoned (resume starts it again)."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self.proc = self.running = None


def _fmt(v) -> str:
    return "n/a" if v is None else f"{v:.2f}"


def random_baseline(cfg, run_dir: str, observations: int, should_stop=lambda: False) -> int:
    """`--run.algo random`: no training; each epoch is the uniform random policy evaluated like a
    learned one, so every figure has something to compare with. Resumable like a run."""
    epoch_log = EpochLog(run_dir)
    evals = Evaluations(epoch_log, os.path.join(run_dir, "config.json"), observations,
                        cfg.run.seed + EVAL_SEED, enabled=True, random_policy=True)
    evals.pending_from_disk(cfg.run.epochs)
    done = {r["epoch"] for r in epoch_log.rows()} | set(evals.queue)
    for k in range(1, cfg.run.epochs + 1):
        if k not in done:
            write_train(epoch_log, k, {"observations": 0, "frames": 0, "train/episodes": 0})  # nothing trains
            evals.add(k)
    evals.finish(True, should_stop)
    return 0 if not should_stop() else 130
