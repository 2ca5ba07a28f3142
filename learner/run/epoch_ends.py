"""The end of each epoch (thesis 5.4): once the run's observations pass an epoch's worth, the
learner writes the train half of that epoch's row, keeps the epoch's checkpoint for good and
queues the evaluation of its frozen weights (learner/run/evaluations.py), which writes the
other half. The train half is written first: a restart from an earlier checkpoint ends the
epoch again, and rewrites it.
"""
from __future__ import annotations

import logging
import os
import time
from typing import Callable

from learner.algos.base import Trainer
from learner.run.checkpoints import Checkpoints
from learner.run.disk import RETRY_S, DiskWrites
from learner.run.epochs import EpochLog, write_train
from learner.run.evaluations import Evaluations
from learner.run.metrics import Stats
from learner.run.runstate import RunState

log = logging.getLogger("learner")


class EpochEnds:
    def __init__(self, size: int, epochs: int, run_state: RunState, trainer: Trainer, stats: Stats,
                 checkpoints: Checkpoints, evals: Evaluations, epoch_log: EpochLog, figures: Callable[[], dict],
                 disk: DiskWrites | None = None):
        """size: observations an epoch; epochs: the run's; figures() -> what else an epoch's row
        says of the learner at its end (the exploration rate); disk: the run directory's writes
        (an epoch's end a full disk refuses is tried again every RETRY_S)."""
        self.size, self.epochs, self.run_state, self.trainer, self.stats = size, epochs, run_state, trainer, stats
        self.checkpoints, self.evals, self.epoch_log, self.figures = checkpoints, evals, epoch_log, figures
        self.disk = disk or DiskWrites()
        self._retry_at = 0.0

    def due(self) -> None:
        """End every epoch the run's observations have passed (one the disk refused: later)."""
        c = self.run_state.c
        while c.observations >= (c.epoch + 1) * self.size:
            if time.monotonic() < self._retry_at:
                return
            k = c.epoch
            if not self.disk.attempt(f"the end of epoch {k + 1}", self._end):
                c.epoch = k  # ended again once the disk has room (the training episodes it took are lost)
                self._retry_at = time.monotonic() + RETRY_S
                return

    def _end(self) -> None:
        c, k = self.run_state.c, self.run_state.c.epoch + 1
        figures = {"observations": c.observations, "frames": c.frames, "updates": self.trainer.updates,
                   "elapsed_s": self.run_state.elapsed_s(), **self.stats.take_epoch(), **self.figures(),
                   "run/weights_version": c.version,
                   "checkpoint": os.path.join(self.run_state.ckpt_dir, f"epoch_{k:04d}.pt")}
        figures.update({key: v for key, v in self.trainer.metrics().items() if key.startswith("losses/")})
        write_train(self.epoch_log, k, figures)
        c.epoch = k
        self.checkpoints.save(name=f"epoch_{k:04d}.pt")
        score = "n/a" if figures["train/score_mean"] is None else f"{figures['train/score_mean']:.2f}"
        log.info("epoch %d/%d ended at %d observations (%d frames), train score %s over %d episodes", k,
                 self.epochs, c.observations, c.frames, score, figures["train/episodes"])
        self.evals.add(k)  # with --run.evaluate false the row is written at once, without eval figures
