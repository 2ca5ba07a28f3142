"""Tune a preset: Optuna draws each trial's settings from the study file's [search], each trial
is an ordinary `doomfleet train` run (resumable, reportable, auditable) in the study's folder,
trials behind the others at an epoch are pruned, and the best settings are written out as a
preset (FOLDER/best.toml), with a table of every trial (FOLDER/results.md).

  doomfleet study studies/NAME.toml                # run it, or carry it on, in studies/NAME
  doomfleet study STUDY.toml --storage postgresql://USER:PASSWORD@HOST/DB
  doomfleet study --join NAME --storage postgresql://USER:PASSWORD@HOST/DB   # more workers, any host
  doomfleet study --show studies/NAME              # the table so far (--show NAME --storage URL)

The study file's format: doomfleet/study/spec.py, and studies/*.toml for examples. By default
the workers meet in a journal file in the study's folder (nothing to start; several workers on
one machine or a shared file system). Killed, or stopped with Ctrl-C, the same command carries
the study on: a trial cut short is marked failed and its settings run again, resumed from its
run's checkpoint; no trial is counted twice. Tune on the study's seed, then report the best
over others: `doomfleet train --config studies/NAME/best.toml --seeds 3 --run.seed 101`.
"""
from __future__ import annotations

import argparse
import os
import sys

from common.config import ConfigError

DESCRIPTION = __doc__


def add_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("study_file", nargs="?", metavar="STUDY.toml", help="the study file: [study], [set] and [search]")
    p.add_argument("--join", metavar="NAME", help="work on the study NAME that --storage holds (its study file is kept there)")
    p.add_argument("--show", metavar="FOLDER_OR_NAME", help="print the study's trials so far: its folder (a journal "
                   "study), or its name with --storage; runs nothing")
    p.add_argument("--dir", help="the study's folder: its journal, trials' run directories and logs, results.md, "
                   "best.toml (default: NAME beside the study file; with --join, studies/NAME here)")
    p.add_argument("--storage", default=os.environ.get("DOOMFLEET_STUDY_STORAGE", ""),
                   help="a database where the workers meet, e.g. postgresql://USER:PASSWORD@HOST/DB (default: "
                   "$DOOMFLEET_STUDY_STORAGE, which keeps a password off the command line; else the journal file "
                   "FOLDER/journal.log)")
    p.add_argument("--storage-file", metavar="FILE", help="read --storage's URL from FILE (a mounted Secret): the "
                   "password stays out of the command line and the environment")
    p.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"], help=argparse.SUPPRESS)


def _show(args) -> int:
    import optuna

    from doomfleet.study import results, spec as specs
    from doomfleet.study.storage import open_storage

    folder = args.dir or (args.show if not args.storage else os.path.join("studies", args.show))
    if not args.storage and not os.path.isfile(os.path.join(folder, "journal.log")):
        raise ConfigError(f"{folder} holds no study journal (journal.log): give the study's folder, or its name "
                          "with --storage URL")
    storage = open_storage(args.storage, folder)
    names = optuna.get_all_study_names(storage)
    name = args.show if args.storage else (names[0] if len(names) == 1 else os.path.basename(folder.rstrip("/")))
    if name not in names:
        raise ConfigError(f"no study {name!r} there; it holds {', '.join(names) or 'none'}")
    study = optuna.load_study(study_name=name, storage=storage)
    from doomfleet.study.storage import stored_path

    spec = specs.parse(study.user_attrs["spec"], name, preset=stored_path(folder, study.user_attrs.get("preset_path")))
    try:
        print(results.table(spec, study))
    except BrokenPipeError:  # `| head`
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0


def _joined(args):
    """(spec, storage, folder) of the study named by --join, from what its storage keeps."""
    import optuna

    from doomfleet.study import spec as specs
    from doomfleet.study.storage import open_storage

    folder = args.dir or os.path.join("studies", args.join)
    if not args.storage and not os.path.isfile(os.path.join(folder, "journal.log")):
        raise ConfigError(f"--join {args.join}: no --storage given, and {folder} holds no study journal (journal.log); "
                          "give the database's URL, or --dir the study's folder")
    storage = open_storage(args.storage, folder)
    try:
        study = optuna.load_study(study_name=args.join, storage=storage)
    except KeyError:
        raise ConfigError(f"no study {args.join!r} in that storage: start it with `doomfleet study STUDY.toml "
                          f"--storage ...` first") from None
    if "spec" not in study.user_attrs:
        raise ConfigError(f"the study {args.join!r} is being made (its study file not stored yet): join it again in a moment")
    os.makedirs(folder, exist_ok=True)
    preset = ""
    if study.user_attrs.get("preset"):
        preset = os.path.join(folder, "preset.toml")  # this host's copy of the settings every trial starts from
        with open(preset, "w") as fh:
            fh.write(study.user_attrs["preset"])
    return specs.parse(study.user_attrs["spec"], args.join, folder, preset=preset), storage, folder


def _started(args):
    """(spec, storage, folder) of the study file given; its text and its preset's kept in the storage."""
    from doomfleet.study import spec as specs
    from doomfleet.study.storage import kept_path, open_storage, stored_path
    from doomfleet.study.worker import created

    spec = specs.read(args.study_file)
    folder = args.dir or os.path.join(os.path.dirname(os.path.abspath(args.study_file)), spec.name)
    storage = open_storage(args.storage, folder)
    study, made_here = created(spec, storage)
    if made_here and spec.preset_first:
        first = specs.preset_values(spec)
        if first is not None:  # the preset itself: what the search has to beat
            study.enqueue_trial(first, user_attrs={"the_preset": True})
        else:
            print("[study] preset_first: the preset's values lie outside the search; it is not a trial", file=sys.stderr)
    had = study.user_attrs.get("spec")
    if had is None:
        study.set_user_attr("spec", spec.text)
        study.set_user_attr("preset_path", kept_path(folder, spec.preset))
        if spec.preset:
            with open(spec.preset) as fh:
                study.set_user_attr("preset", fh.read())
    elif had != spec.text:  # the same study with another number of trials is carried on; another is refused
        before = specs.parse(had, spec.name, preset=stored_path(folder, study.user_attrs.get("preset_path")))
        if before.identity(study.user_attrs.get("preset", "")) != spec.identity():
            raise ConfigError(f"the study {spec.name!r} there was made from another study file (only [study] trials "
                              f"may change): carry it on with that file, or give this one another [study] name "
                              f"(or --dir)")
        study.set_user_attr("spec", spec.text)  # workers that join from now on read the new number of trials
    if made_here:
        study.set_user_attr("ready", True)  # its preset trial is queued: joiners may ask for trials now
    else:
        _wait_until_ready(study)
    return spec, storage, folder


def _wait_until_ready(study, timeout_s: float = 60.0) -> None:
    """A worker that joined a study as it was being made waits for its maker to queue the preset
    trial (it would otherwise draw trial 0 itself); a study that has trials (one made before
    this mark existed) is ready."""
    import time

    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if study.user_attrs.get("ready") or study.get_trials(deepcopy=False):
            return
        time.sleep(0.2)


def _storage_from_file(args) -> None:
    if args.storage_file:
        try:
            with open(args.storage_file) as fh:
                args.storage = fh.read().strip()
        except OSError as e:
            raise ConfigError(f"--storage-file {args.storage_file}: {e.strerror}") from None


def run(args) -> int:
    try:
        _storage_from_file(args)
        if args.show:
            return _show(args)
        if bool(args.join) == bool(args.study_file):
            raise ConfigError("give a study file (STUDY.toml), or --join NAME with --storage, or --show")
        spec, storage, folder = _joined(args) if args.join else _started(args)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    from doomfleet.study.worker import work

    print(f"study {spec.name}: {spec.trials} trials, in {folder}{' (storage ' + args.storage.split('@')[-1] + ')' if args.storage else ''}",
          file=sys.stderr)
    return work(spec, storage, folder)
