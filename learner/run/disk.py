"""Writes to the run directory that a full (or failing) disk may refuse: the metrics rows, an
epoch's end, an epoch's row. The learner says so once a streak, counts them
(`run/write_failures`) and trains on: a checkpoint is written whole or not at all
(common/files.atomic_write), so the last good one stays, and a resume starts from it. When a
write succeeds again it says so too. What could not be written is lost (a metrics row), or
tried again (an epoch's end, every RETRY_S).
"""
from __future__ import annotations

import logging
from typing import Callable

from common.metric_names import Metric

log = logging.getLogger("learner")

RETRY_S = 10.0  # an epoch's end that could not be written is tried again this often
METRICS = (Metric("run/write_failures", "writes to the run directory that failed (a full disk, say): metrics rows, "
                  "epochs' ends and rows; the periodic checkpoints' own are run/checkpoint_failures", "counter"),)


class DiskWrites:
    def __init__(self):
        self.failures = 0
        self.failing: str | None = None  # what failed first in the current streak

    def attempt(self, what: str, write: Callable[[], object]) -> bool:
        """write(), or False (said, counted) where the disk refused it."""
        try:
            write()
        except OSError as e:
            self.failures += 1
            if self.failing is None:
                self.failing = what
                log.error("cannot write %s to the run directory (%s): training goes on and the last good "
                          "checkpoint stays; until the disk has room, rows are lost and checkpoints fail", what,
                          e.strerror or e)
            return False
        if self.failing is not None:
            log.warning("the run directory takes writes again (%d failed since %s could not be written)",
                        self.failures, self.failing)
            self.failing = None
        return True

    def figures(self) -> dict:
        return {"run/write_failures": self.failures}
