"""`doomfleet train --seeds N`: the same settings under N seeds, one run after another, each an
ordinary run directory (PARENT/seed{s}: resumable, reportable, auditable), then `doomfleet
report` over them: the agent's IQM and 95% interval per epoch, in PARENT/report.png and .md.

The seeds are --run.seed, --run.seed + 1, ...; each run's evaluation games are seeded apart from
every training game (actor/env.py's engine_seed). Killed or stopped, the same command with
--run-dir PARENT carries on: runs that finished are skipped, the one cut short is resumed from
its checkpoint. Each run is its own `doomfleet train` process (a stop reaches it, and it ends
with a checkpoint as a single run does).
"""
from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
import time

from common.config import Config, ConfigError
from common.files import write_json
from common.flags import layered
from common.stopping import die_with_parent

log = logging.getLogger("doomfleet")
MANIFEST = "seeds.json"


def _without(argv: list, flag: str, takes_value: bool = True) -> list:
    """argv without `flag` (and its value), in either form (--flag V, --flag=V)."""
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a == flag:
            skip = takes_value
        elif not a.startswith(flag + "="):
            out.append(a)
    return out


def finished(run_dir: str) -> bool:
    """The run's last epoch is in its epochs.jsonl, evaluated (or evaluations are off)."""
    from learner.run.epochs import read_rows

    from doomfleet.seedgroups import config

    try:
        run = config(run_dir)["run"]
        epochs, evaluated = int(run["epochs"]), bool(run.get("evaluate", True))
    except (KeyError, TypeError, ValueError):
        return False
    last = [r for r in read_rows(os.path.join(run_dir, "epochs.jsonl")) if r.get("epoch") == epochs]
    return bool(last) and (not evaluated or any(isinstance(r.get("eval/score_mean"), (int, float)) for r in last))


def _settings(args) -> Config:
    """The settings the runs share (defaults < --config < flags), read without torch."""
    return layered(Config(), args)


def _parent(args, cfg: Config, seeds: list) -> str:
    given = (getattr(args, "run_dir", None) or getattr(args, "resume", None) or "").rstrip("/")
    if given:
        return given
    scenario = os.path.splitext(os.path.basename(cfg.env.scenario))[0]
    return os.path.join(cfg.run.run_root, f"{scenario}__{cfg.run.algo}__seeds{seeds[0]}-{seeds[-1]}__{int(time.time())}")


def _manifest(parent: str, seeds: list, shared: list) -> None:
    """PARENT/seeds.json: the seeds and the shared command line; a PARENT made for other seeds is refused."""
    path = os.path.join(parent, MANIFEST)
    if os.path.isfile(path):
        with open(path) as fh:
            had = json.load(fh)
        if had.get("seeds") != seeds:
            raise ConfigError(f"{parent} holds the runs of seeds {had.get('seeds')}, not {seeds}: give the same "
                              f"--run.seed and --seeds to carry on, or another --run-dir")
    os.makedirs(parent, exist_ok=True)
    write_json(path, {"seeds": seeds, "argv": shared}, durable=True, indent=2)


def run(args, argv: list, count: int) -> int:
    """Train `count` seeds one after another (argv: the `doomfleet train` command line after
    `train`), then report them. 0 when every run finished; a run's own exit code when one failed;
    130 when stopped (the command to carry on is logged)."""
    try:
        cfg = _settings(args)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    seeds = [cfg.run.seed + i for i in range(count)]
    shared = argv
    for flag in ("--seeds", "--run-dir", "--resume", "--run.seed"):  # each run is given its own
        shared = _without(shared, flag)
    parent = _parent(args, cfg, seeds)
    try:
        _manifest(parent, seeds, shared)
    except (ConfigError, OSError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    again = f"doomfleet train {' '.join(shared)} --run.seed {seeds[0]} --seeds {count} --run-dir {parent}"
    stopped, child = [], [None]

    def stop(signum, frame):  # a stop reaches the run now going, which ends with a checkpoint
        stopped.append(signum)
        if child[0] is not None and child[0].poll() is None:
            child[0].send_signal(signum)

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, stop)
    dirs = []
    for i, seed in enumerate(seeds, 1):
        run_dir = os.path.join(parent, f"seed{seed}")
        dirs.append(run_dir)
        if finished(run_dir):
            log.info("seed %d (%d of %d): finished before, in %s", seed, i, count, run_dir)
            continue
        log.info("seed %d (%d of %d): %s", seed, i, count, run_dir)
        child[0] = subprocess.Popen([sys.executable, "-m", "doomfleet.cli", "train", *shared, "--run.seed", str(seed),
                                     "--run-dir", run_dir], preexec_fn=die_with_parent)  # no run goes on alone
        rc = child[0].wait()
        if stopped:
            log.warning("stopped at seed %d; to carry on: %s", seed, again)
            return 130
        if rc != 0:
            log.error("seed %d's run failed (exit code %d); to carry on once that is mended: %s", seed, rc, again)
            return rc
    return _report(parent, dirs)


def _report(parent: str, dirs: list) -> int:
    from doomfleet.report import write

    log.info("every seed finished; the agent over its seeds: %s/report.md", parent)
    return write(dirs, os.path.join(parent, "report.png"))
