"""`doomfleet report RUN_DIR [RUN_DIR ...]`: train and evaluation score per epoch, several runs
on one figure (DQN beside A3C, as the thesis compares them), and a markdown table."""
from __future__ import annotations

import argparse
import json
import os
import sys

from common.flags import add_options, read_options
from common.options import ReportOptions
from learner.run.epochs import read_rows

PANELS = [("train/score_mean", "training score (episodes during the epoch)"),
          ("eval/score_mean", "evaluation score (frozen weights)"),
          ("eval/kills_mean", "kills per evaluation episode"),
          ("eval/length_mean", "evaluation episode length (observations)")]


def label(run_dir: str) -> str:
    """'algo on scenario (seed s)' from the run's config, else the folder's name."""
    try:
        with open(os.path.join(run_dir, "config.json")) as fh:
            cfg = json.load(fh)
        scenario = os.path.splitext(os.path.basename(str(cfg["env"]["scenario"])))[0]
        extra = " delta" if cfg["env"].get("delta_frames") else ""
        return f"{cfg['run']['algo']}{extra} on {scenario} (seed {cfg['run']['seed']})"
    except (OSError, ValueError, KeyError, TypeError):
        return os.path.basename(run_dir.rstrip("/"))


PLACES = {"run.run_root", "run.run_dir", "run.run_id", "service.port", "service.host", "service.metrics_port"}


def settings(run_dir: str) -> dict:
    """The run's config as flat 'section.field' -> value (empty if it cannot be read)."""
    try:
        with open(os.path.join(run_dir, "config.json")) as fh:
            cfg = json.load(fh)
        return {f"{section}.{k}": json.dumps(v) for section, fields in cfg.items() if isinstance(fields, dict)
                for k, v in fields.items()}
    except (OSError, ValueError):
        return {}


def differences(run_dirs: list) -> dict:
    """For runs whose labels are alike, what sets each apart: 'field=value' of the settings that
    differ among them (where they run, ports and paths left out), at most four."""
    flat = {d: settings(d) for d in run_dirs}
    keys = sorted({k for f in flat.values() for k in f} - PLACES)
    differ = [k for k in keys if len({f.get(k) for f in flat.values()}) > 1]
    def shown(f: dict, k: str) -> str:
        v = json.loads(f[k]) if k in f else "-"
        return json.dumps(v) if isinstance(v, bool) or v is None else str(v)

    return {d: ", ".join(f"{k}={shown(f, k)}" for k in differ[:4]) for d, f in flat.items()}


def load_runs(run_dirs: list) -> dict:
    runs, alike = {}, {}
    for d in run_dirs:
        if not os.path.isfile(os.path.join(d, "config.json")):
            raise SystemExit(f"{d} is not a doomfleet run directory (no config.json)")
        alike.setdefault(label(d), []).append(d)
    for base, dirs in alike.items():
        apart = differences(dirs) if len(dirs) > 1 else {}
        for d in dirs:
            name, k = base + (f" [{apart[d]}]" if apart.get(d) else ""), 2
            while name in runs:
                name, k = f"{base} #{k}", k + 1
            runs[name] = sorted(read_rows(os.path.join(d, "epochs.jsonl")), key=lambda r: r["epoch"])
    return runs


def plot(runs: dict, out: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    fig, axes = plt.subplots(2, 2, figsize=(12, 8), constrained_layout=True)
    for ax, (key, title) in zip(axes.flat, PANELS):
        for name, rows in runs.items():
            pts = [(r["epoch"], r[key]) for r in rows if isinstance(r.get(key), (int, float))]
            if not pts:
                continue
            xs, ys = zip(*pts)
            (line,) = ax.plot(xs, ys, marker="o", label=name)
            if key == "eval/score_mean":
                sd = [r.get("eval/score_std") or 0.0 for r in rows if isinstance(r.get(key), (int, float))]
                ax.fill_between(xs, [y - s for y, s in zip(ys, sd)], [y + s for y, s in zip(ys, sd)],
                                color=line.get_color(), alpha=0.15)
        ax.set_title(title)
        ax.set_xlabel("epoch")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
    handles, labels = axes.flat[1].get_legend_handles_labels()
    if not handles:
        handles, labels = axes.flat[0].get_legend_handles_labels()
    if handles:
        # as many columns as fit the figure's width (long names, runs told apart by their settings: one)
        ncol = max(1, min(3, len(labels), 150 // max(len(x) for x in labels)))
        fig.legend(handles, labels, loc="outside lower center", ncol=ncol)
    fig.savefig(out, dpi=100)
    plt.close(fig)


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


def add_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dirs", nargs="+", metavar="RUN_DIR", help="run directories (runs/...), one line each")
    add_options(p, ReportOptions)


def run(args) -> int:
    o = read_options(args, ReportOptions)
    runs = load_runs(args.run_dirs)
    if not any(runs.values()):
        print("no finished epochs in these runs yet (epochs.jsonl is written after each epoch's evaluation)",
              file=sys.stderr)
        return 1
    plot(runs, o.out)
    md = table(runs)
    table_path = o.table or os.path.splitext(o.out)[0] + ".md"
    with open(table_path, "w") as fh:
        fh.write(md + "\n")
    print(md)
    print(f"\nwrote {o.out} and {table_path}", file=sys.stderr)
    return 0
