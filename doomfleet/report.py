"""`doomfleet report RUN_DIR [RUN_DIR ...]`: training and evaluation score and kills per epoch,
against decisions and against wall time, several runs on one figure (DQN beside A3C, as the
thesis compares them), and markdown tables.

Runs of the same settings but each with a seed of its own (`doomfleet train --seeds N`) are one
agent: its curve is the interquartile mean over the seeds, its band and the tables' brackets a
95% stratified-bootstrap interval (rliable's method; common/intervals.py), per epoch. One run's
band is the spread of its evaluation episodes (± one standard deviation), not an interval."""
from __future__ import annotations

import argparse
import json
import os
import sys

from common.flags import add_options, read_options
from common.options import ReportOptions
from doomfleet import seedgroups
from doomfleet.report_plot import plot
from learner.run.epochs import read_rows

EVAL, RAW, KILLS, TRAIN = "eval/score_mean", "eval/raw_score_mean", "eval/kills_mean", "train/score_mean"


def label(run_dir: str, seeds: list | None = None) -> str:
    """'algo on scenario (seed s)' from the run's config (with `seeds`: '(seeds 1, 2, 3)'), else
    the folder's name."""
    cfg = seedgroups.config(run_dir)
    try:
        scenario = os.path.splitext(os.path.basename(str(cfg["env"]["scenario"])))[0]
        extra = " delta" if cfg["env"].get("delta_frames") else ""
        which = f"seeds {', '.join(map(str, seeds))}" if seeds else f"seed {cfg['run']['seed']}"
        return f"{cfg['run']['algo']}{extra} on {scenario} ({which})"
    except (KeyError, TypeError):
        return os.path.basename(run_dir.rstrip("/"))


def differences(run_dirs: list) -> dict:
    """For runs whose labels are alike, what sets each apart: 'field=value' of the settings that
    differ among them (where they run, ports and paths left out), at most four."""
    flat = {d: seedgroups.settings(d) for d in run_dirs}
    keys = sorted({k for f in flat.values() for k in f} - seedgroups.PLACES)
    differ = [k for k in keys if len({f.get(k) for f in flat.values()}) > 1]

    def shown(f: dict, k: str) -> str:
        v = json.loads(f[k]) if k in f else "-"
        return json.dumps(v) if isinstance(v, bool) or v is None else str(v)

    return {d: ", ".join(f"{k}={shown(f, k)}" for k in differ[:4]) for d, f in flat.items()}


def _named(entries: list) -> dict:
    """entries: (label, a run directory that stands for it, what goes under the name). Names
    alike are told apart by the settings that differ, then by #2, #3."""
    alike: dict = {}
    for base, d, what in entries:
        alike.setdefault(base, []).append((d, what))
    out = {}
    for base, items in alike.items():
        apart = differences([d for d, _ in items]) if len(items) > 1 else {}
        for d, what in items:
            name, k = base + (f" [{apart[d]}]" if apart.get(d) else ""), 2
            while name in out:
                name, k = f"{base} #{k}", k + 1
            out[name] = what
    return out


def _rows(run_dir: str) -> list:
    return sorted(read_rows(os.path.join(run_dir, "epochs.jsonl")), key=lambda r: r["epoch"])


def _checked(run_dirs: list) -> None:
    for d in run_dirs:
        if not os.path.isfile(os.path.join(d, "config.json")):
            raise SystemExit(f"{d} is not a doomfleet run directory (no config.json)")


def load(run_dirs: list) -> tuple:
    """(single runs: name -> epoch rows, seed groups: name -> each run's epoch rows). Runs of
    the same settings, each with a seed of its own, are one group."""
    _checked(run_dirs)
    singles, groups = [], []
    for dirs in seedgroups.by_settings(run_dirs):
        if seedgroups.is_seed_group(dirs):
            seeds = sorted((seedgroups.seed_of(d) for d in dirs), key=json.dumps)
            groups.append((label(dirs[0], seeds), dirs[0], [_rows(d) for d in dirs]))
        else:
            singles += [(label(d), d, _rows(d)) for d in dirs]
    order = {d: i for i, d in enumerate(run_dirs)}
    singles.sort(key=lambda e: order[e[1]])
    return _named(singles), _named(groups)


def load_runs(run_dirs: list) -> dict:
    """name -> epoch rows of each run, every run on its own."""
    _checked(run_dirs)
    return _named([(label(d), d, _rows(d)) for d in run_dirs])


def _f(v, digits: int = 2) -> str:
    return f"{v:,.{digits}f}" if isinstance(v, (int, float)) else "–"


def table(runs: dict) -> str:
    lines = ["| run | epochs | observations | frames | final eval score | best eval score (epoch) | "
             "final train score | kills | deaths | episode length | shooting | stuck |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, rows in runs.items():
        if not rows:
            lines.append(f"| {name} | 0 | | | | | | | | | | |")
            continue
        last = rows[-1]
        evals = [r for r in rows if isinstance(r.get("eval/score_mean"), (int, float))]
        best = max(evals, key=lambda r: r["eval/score_mean"]) if evals else None
        lines.append(" | ".join([
            f"| {name}", str(len(rows)), f"{last.get('observations') or 0:,}", f"{last.get('frames') or 0:,}",
            f"{_f(last.get('eval/score_mean'))} ± {_f(last.get('eval/score_std'))}",
            f"{_f(best['eval/score_mean'])} ({best['epoch']})" if best else "–",
            _f(last.get("train/score_mean")), _f(last.get("eval/kills_mean")), _f(last.get("eval/deaths_mean")),
            _f(last.get("eval/length_mean"), 1), _f(last.get("eval/attack_fraction")),
            _f(last.get("eval/stuck_fraction"))]) + " |")
    return "\n".join(lines)


def _est(e) -> str:
    return "–" if e is None else f"{e} (n={e.runs})" if e.runs > 1 else f"{e.point:.2f} (one run)"


def group_table(groups: dict) -> str:
    """Each agent over its seeds: the IQM [95% interval] of the runs' last evaluation, and of
    the epoch whose IQM is best (the score as trained on, and the game's own reward)."""
    lines = ["| agent | seeds | epochs | decisions | final eval score, IQM [95% CI] | final raw score, IQM [95% CI] | "
             "best epoch, IQM [95% CI] | final kills, IQM [95% CI] | final train score, IQM [95% CI] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, runs in groups.items():
        points = seedgroups.per_epoch(runs, EVAL)
        best = max(points, key=lambda p: p.estimate.point) if points else None
        lines.append(" | ".join([
            f"| {name}", str(len(runs)), str(min(len(rows) for rows in runs)),
            f"{points[-1].decisions:,.0f}" if points else "–", _est(seedgroups.final(runs, EVAL)),
            _est(seedgroups.final(runs, RAW)), f"{_est(best.estimate)}, epoch {best.epoch}" if best else "–",
            _est(seedgroups.final(runs, KILLS)), _est(seedgroups.final(runs, TRAIN))]) + " |")
    return "\n".join(lines)


def epoch_table(groups: dict) -> str:
    """Each agent's evaluations epoch by epoch: the IQM [95% interval] over the seeds that got there."""
    lines = ["| agent | epoch | decisions (median) | wall time (median) | eval score, IQM [95% CI] | "
             "raw score, IQM [95% CI] | kills, IQM [95% CI] | seeds |", "|---|---|---|---|---|---|---|---|"]
    for name, runs in groups.items():
        raw = {p.epoch: p.estimate for p in seedgroups.per_epoch(runs, RAW)}
        kills = {p.epoch: p.estimate for p in seedgroups.per_epoch(runs, KILLS)}
        for p in seedgroups.per_epoch(runs, EVAL):
            wall = "–" if p.elapsed_s is None else f"{p.elapsed_s / 60:.1f} min"
            lines.append(f"| {name} | {p.epoch} | {p.decisions:,.0f} | {wall} | {p.estimate} | "
                         f"{raw.get(p.epoch, '–')} | {kills.get(p.epoch, '–')} | {p.estimate.runs} |")
    return "\n".join(lines)


def add_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dirs", nargs="+", metavar="RUN_DIR",
                   help="run directories (runs/...): one line each, or one agent for runs that differ only in seed")
    add_options(p, ReportOptions)


def run(args) -> int:
    o = read_options(args, ReportOptions)
    return write(args.run_dirs, o.out, o.table)


def write(run_dirs: list, out: str, table_path: str = "") -> int:
    """The figure at `out` and the tables at `table_path` (empty: beside the figure, .md) of
    these runs; the tables printed too. 1 when no run has finished an epoch yet."""
    singles, groups = load(run_dirs)
    if not any(singles.values()) and not any(any(runs) for runs in groups.values()):
        print("no finished epochs in these runs yet (epochs.jsonl is written after each epoch's evaluation)",
              file=sys.stderr)
        return 1
    plot(singles, groups, out)
    parts = []
    if groups:
        parts += ["Over seeds: the interquartile mean and its 95% stratified-bootstrap interval.", "",
                  group_table(groups), "", epoch_table(groups)]
    if singles:
        parts += ([""] if parts else []) + [table(singles)]
    md = "\n".join(parts)
    table_path = table_path or os.path.splitext(out)[0] + ".md"
    with open(table_path, "w") as fh:
        fh.write(md + "\n")
    print(md)
    print(f"\nwrote {out} and {table_path}", file=sys.stderr)
    return 0
