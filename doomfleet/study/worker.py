"""A study's worker: asks Optuna for a trial, runs it (doomfleet/study/trial.py), tells the
result, until the study has its trials. Any number of workers share a study through its
storage; Optuna gives each trial to one of them. A worker killed mid-trial leaves that trial
RUNNING with a lease that lapses (or, on this host, a process that is gone): the next worker to
look marks it FAILED, which only one can do, and queues its settings again, to be resumed from
its run directory where that directory is at hand. So no trial is counted twice, and none is
lost.
"""
from __future__ import annotations

import logging
import os
import signal
import socket
import time
import zlib

from doomfleet.study import results
from doomfleet.study.spec import Spec
from doomfleet.study.storage import kept_path, stored_path
from doomfleet.study.trial import LEASE_S, Lost, Running, me

log = logging.getLogger("doomfleet")
DONE = ("COMPLETE", "PRUNED")
WAIT_S = 5.0  # between looks while other workers finish the last trials
GONE_WAIT_S = 120.0
FAILS_IN_A_ROW = 3  # a worker whose trials' runs fail this many times in a row stops: something is wrong with them all  # how long a reclaimed trial's old process may take to stop before its run is resumed


def load(spec: Spec, storage):
    """The study, created in the storage if it is not there yet. Each worker's sampler draws
    from spec.sampler_seed and the worker's own identity: two workers never draw alike."""
    import optuna

    seed = (spec.sampler_seed * 1_000_003 + zlib.crc32(me().encode())) % 2**31
    sampler = (optuna.samplers.TPESampler(seed=seed) if spec.sampler == "tpe"
               else optuna.samplers.RandomSampler(seed=seed))
    pruner = (optuna.pruners.MedianPruner(n_startup_trials=spec.startup_trials, n_warmup_steps=0)
              if spec.pruner == "median" else optuna.pruners.NopPruner())
    try:  # loaded first: a journal keeps every attempt to create, even one refused
        return optuna.load_study(study_name=spec.name, storage=storage, sampler=sampler, pruner=pruner)
    except KeyError:
        pass
    try:
        return optuna.create_study(study_name=spec.name, storage=storage, direction=spec.direction, sampler=sampler,
                                   pruner=pruner)
    except optuna.exceptions.DuplicatedStudyError:
        return optuna.load_study(study_name=spec.name, storage=storage, sampler=sampler, pruner=pruner)


def created(spec: Spec, storage) -> tuple:
    """(the study, whether this call made it): of workers that start together, one makes it."""
    import optuna

    try:
        optuna.load_study(study_name=spec.name, storage=storage)
        return load(spec, storage), False
    except KeyError:
        pass
    try:
        optuna.create_study(study_name=spec.name, storage=storage, direction=spec.direction)
    except optuna.exceptions.DuplicatedStudyError:
        return load(spec, storage), False
    return load(spec, storage), True


def _alive(pid) -> bool:
    try:
        os.kill(int(pid), 0)
        return True
    except (OSError, ValueError, TypeError):
        return False


def _gone(t) -> bool:
    """A RUNNING trial whose worker is gone: its lease lapsed, or it ran on this host and its
    process is no more."""
    owner = str(t.user_attrs.get("worker", ""))
    host, _, pid = owner.rpartition(":")
    if owner and owner != me() and host == socket.gethostname() and not _alive(pid):
        return True
    return time.time() > float(t.user_attrs.get("lease_until", t.datetime_start.timestamp() + LEASE_S))


def reclaim(study) -> None:
    """Fail each RUNNING trial whose worker is gone and queue its settings again (to resume its run)."""
    from optuna.exceptions import UpdateFinishedTrialError
    from optuna.trial import TrialState

    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        if not _gone(t):
            continue
        try:
            study._storage.set_trial_state_values(t._trial_id, TrialState.FAIL)
        except (UpdateFinishedTrialError, RuntimeError):
            continue  # another worker reclaimed it first
        resume = {k: t.user_attrs[k] for k in ("run_dir", "pid", "worker") if k in t.user_attrs}
        study.enqueue_trial(t.params, user_attrs={"resume_from": resume, "retry_of": t.number},
                            skip_if_exists=False)
        log.warning("trial %d: its worker (%s) is gone; marked failed, its settings queued again", t.number,
                    t.user_attrs.get("worker", "?"))


def _counts(study) -> tuple:
    trials = study.get_trials(deepcopy=False)
    done = sum(t.state.name in DONE for t in trials)
    return done, sum(t.state.name in ("RUNNING", "WAITING") for t in trials)


def _run_dir(trial, folder: str) -> str:
    """The trial's run directory: the one it resumes (a reclaimed trial's, if on this host),
    else a new one named by its number."""
    resume = trial.user_attrs.get("resume_from") or {}
    old = stored_path(folder, resume.get("run_dir"))
    if old and os.path.isdir(old) and str(resume.get("worker", "")).rpartition(":")[0] == socket.gethostname():
        end = time.monotonic() + GONE_WAIT_S
        while _alive(resume.get("pid")) and time.monotonic() < end:  # the old run ends with a checkpoint
            time.sleep(1)
        return old
    return os.path.join(folder, "trials", f"{trial.number:04d}")


def work(spec: Spec, storage, folder: str) -> int:
    """Run trials until the study has spec.trials finished (complete or pruned). 0 then; 130
    when stopped (its trial queued again, to be resumed)."""
    from optuna.trial import TrialState

    study = load(spec, storage)
    stopped = []
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda signum, frame: stopped.append(signum))
    os.makedirs(os.path.join(folder, "trials"), exist_ok=True)
    failed_in_a_row = 0
    while not stopped:
        reclaim(study)
        done, going = _counts(study)
        if done >= spec.trials:
            break
        waiting = any(t.state == TrialState.WAITING for t in study.get_trials(deepcopy=False))
        if done + going >= spec.trials and not waiting:
            time.sleep(WAIT_S)  # the last trials are others'; stay to reclaim any whose worker dies
            continue
        trial = study.ask()
        params = {d.key: d.draw(trial) for d in spec.space}
        run_dir = _run_dir(trial, folder)
        for k, v in (("run_dir", kept_path(folder, run_dir)), ("worker", me()), ("lease_until", time.time() + LEASE_S)):
            study._storage.set_trial_user_attr(trial._trial_id, k, v)
        shown = ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in params.items())
        log.info("trial %d (%d of %d finished): %s%s", trial.number, done, spec.trials, shown,
                 f"; resuming {run_dir}" if run_dir != os.path.join(folder, "trials", f"{trial.number:04d}") else "")
        started = time.monotonic()
        try:
            state, value = Running(study, trial, spec, params, run_dir, lambda: bool(stopped)).run(
                os.path.join(folder, "trials", f"{trial.number:04d}.log"))
        except Lost:
            log.warning("trial %d was reclaimed by another worker (this one was not heard of for %.0f s): "
                        "nothing of it counted here", trial.number, LEASE_S)
            continue
        if stopped:  # the run was stopped with us: queue it again, to be resumed
            study.tell(trial, state=TrialState.FAIL)
            study.enqueue_trial(params, user_attrs={"resume_from": {"run_dir": kept_path(folder, run_dir), "worker": me()},
                                                    "retry_of": trial.number})
            log.warning("stopped during trial %d; it is queued again and resumes from %s", trial.number, run_dir)
            break
        if state == "complete":
            study.tell(trial, value)
        else:
            study.tell(trial, state=TrialState.PRUNED if state == "pruned" else TrialState.FAIL)
        failed_in_a_row = failed_in_a_row + 1 if state == "failed" else 0
        if failed_in_a_row >= FAILS_IN_A_ROW:
            log.error("%d trials' runs failed in a row (the last's log: %s): this worker stops; mend what they "
                      "say and start it again", failed_in_a_row, os.path.join(folder, "trials", f"{trial.number:04d}.log"))
            results.write(spec, study, folder)
            return 1
        best = results.best(study)
        log.info("trial %d: %s%s in %.1f min; best so far %s", trial.number, state,
                 "" if value is None else f" at {value:.2f}" if state == "complete" else f" after epoch {value}",
                 (time.monotonic() - started) / 60,
                 f"{best.value:.2f} (trial {best.number})" if best else "none")
        results.write(spec, study, folder)
    results.write(spec, study, folder)
    return 130 if stopped else 0
