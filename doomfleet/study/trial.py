"""One trial of a study: an ordinary `doomfleet train` run in the study's folder, with the
trial's settings as flags, watched epoch by epoch. Each evaluated epoch is reported to Optuna
(its pruner may stop the run: a SIGINT, so it ends with a checkpoint like any stopped run), and
the finished run's epoch rows give the trial's value (spec.objective). While it runs, the
worker renews the trial's lease; a trial whose lease lapses is another worker's to reclaim
(doomfleet/study/worker.py), and this worker, finding it so, stops its run and counts nothing.
"""
from __future__ import annotations

import json
import logging
import os
import signal
import socket
import subprocess
import sys
import time

from common.stopping import die_with_parent
from doomfleet.study.spec import Spec, objective
from learner.run.epochs import read_rows

log = logging.getLogger("doomfleet")
LEASE_S = 60.0  # a trial's worker not heard of for this long is gone: its trial may be reclaimed
RENEW_S = 10.0
POLL_S = 1.0


def me() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def flag_value(v) -> str:
    return json.dumps(v) if isinstance(v, bool) else str(v)


def command(spec: Spec, params: dict, run_dir: str) -> list:
    cmd = [sys.executable, "-m", "doomfleet.cli", "train"]
    if spec.preset:
        cmd += ["--config", spec.preset]
    for key, value in {**spec.fixed, **params}.items():
        cmd += [f"--{key}", flag_value(value)]
    cmd += ["--run.seed", str(spec.seed), "--run-dir", run_dir]
    return cmd + (["--workers", str(spec.workers)] if spec.workers else [])


class Lost(Exception):
    """The trial was reclaimed by another worker (its lease had lapsed): nothing of it is ours to tell."""


class Running:
    """A trial this worker runs: its lease, its epochs reported, its process."""

    def __init__(self, study, trial, spec: Spec, params: dict, run_dir: str, stopping=lambda: False):
        """stopping() -> whether the worker was told to stop: the run is then stopped too."""
        self.study, self.trial, self.spec, self.params, self.run_dir = study, trial, spec, params, run_dir
        self.stopping = stopping
        self.storage = study._storage
        self.reported: set = set()
        self._renewed = 0.0

    def renew(self) -> None:
        from optuna.trial import TrialState

        now = time.time()
        if now - self._renewed < RENEW_S:
            return
        if self.storage.get_trial(self.trial._trial_id).state != TrialState.RUNNING:
            raise Lost()
        self.storage.set_trial_user_attr(self.trial._trial_id, "lease_until", now + LEASE_S)
        self._renewed = now

    def report_epochs(self) -> bool:
        """Report each newly evaluated epoch; True when the pruner says stop."""
        rows = read_rows(os.path.join(self.run_dir, "epochs.jsonl"))
        for r in sorted(rows, key=lambda r: r.get("epoch", 0)):
            e, v = r.get("epoch"), r.get(self.spec.objective)
            if isinstance(e, int) and e not in self.reported and isinstance(v, (int, float)):
                self.trial.report(float(v), e)
                self.reported.add(e)
                if self.trial.should_prune():
                    return True
        return False

    def run(self, log_path: str) -> tuple:
        """(state, value): 'complete' with the trial's value, 'pruned' with the last epoch it
        reported, 'failed' or 'stopped' with None. Raises Lost when another worker reclaimed it."""
        cmd = command(self.spec, self.params, self.run_dir)
        with open(log_path, "a") as out:
            out.write(f"# {' '.join(cmd)}\n")
            out.flush()
            # killed outright, the worker takes its run with it: the run ends with a checkpoint
            # instead of training on beside the trial's next owner
            child = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, preexec_fn=die_with_parent)
        self.storage.set_trial_user_attr(self.trial._trial_id, "pid", child.pid)
        try:
            while child.poll() is None:
                if self.stopping():  # (a Ctrl-C reached it already; a SIGTERM to the worker alone did not)
                    child.send_signal(signal.SIGTERM)
                    child.wait()
                    return "stopped", None
                self.renew()
                if self.report_epochs():
                    child.send_signal(signal.SIGINT)  # it ends with a checkpoint; its epochs stay on disk
                    child.wait()
                    return "pruned", max(self.reported)
                time.sleep(POLL_S)
        except BaseException:  # Lost, or this worker stopped: the run must not go on alone
            if child.poll() is None:
                child.send_signal(signal.SIGTERM)
                child.wait()
            raise
        self.renew()
        if self.report_epochs():
            return "pruned", max(self.reported)
        value = objective(self.spec, read_rows(os.path.join(self.run_dir, "epochs.jsonl")))
        if child.returncode != 0 or value is None:
            log.error("trial %d: its run ended with exit code %s%s; its log: %s", self.trial.number, child.returncode,
                      "" if value is not None else f" before its last epoch's {self.spec.objective}", log_path)
            return "failed", None
        return "complete", value
