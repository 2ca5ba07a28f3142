"""`doomfleet report`'s figure: four panels, the evaluation score against decisions and against
wall time, kills per evaluation episode and the training score against decisions. A single
run is a line with its evaluation episodes' spread (± one standard deviation) as a band; an
agent over seeds its IQM with the 95% stratified-bootstrap interval as the band."""
from __future__ import annotations

from doomfleet import seedgroups

# (the figure, its x: "decisions" or "wall", the panel's title)
PANELS = [("eval/score_mean", "decisions", "evaluation score (frozen weights)"),
          ("eval/score_mean", "wall", "evaluation score against wall time"),
          ("eval/kills_mean", "decisions", "kills per evaluation episode"),
          ("train/score_mean", "decisions", "training score (episodes during the epoch)")]
XLABEL = {"decisions": "decisions (agent steps: observations)", "wall": "wall time (minutes)"}


def _x(row_or_point, axis: str):
    if axis == "wall":
        s = row_or_point.get("elapsed_s") if isinstance(row_or_point, dict) else row_or_point.elapsed_s
        return None if not isinstance(s, (int, float)) else s / 60
    return float(row_or_point.get("observations") or 0) if isinstance(row_or_point, dict) else row_or_point.decisions


def _single(ax, name: str, rows: list, key: str, axis: str) -> None:
    pts = [(_x(r, axis), r[key], r.get("eval/score_std") or 0.0) for r in rows
           if isinstance(r.get(key), (int, float)) and _x(r, axis) is not None]
    if not pts:
        return
    xs, ys, sd = zip(*pts)
    (line,) = ax.plot(xs, ys, marker="o", label=name)
    if key == "eval/score_mean":
        ax.fill_between(xs, [y - s for y, s in zip(ys, sd)], [y + s for y, s in zip(ys, sd)],
                        color=line.get_color(), alpha=0.15)


def _group(ax, name: str, runs: list, key: str, axis: str) -> None:
    pts = [p for p in seedgroups.per_epoch(runs, key, reps=10_000) if _x(p, axis) is not None]
    if not pts:
        return
    xs = [_x(p, axis) for p in pts]
    (line,) = ax.plot(xs, [p.estimate.point for p in pts], marker="s", linewidth=2,
                      label=f"{name}: IQM, 95% CI")
    ax.fill_between(xs, [p.estimate.low for p in pts], [p.estimate.high for p in pts], color=line.get_color(),
                    alpha=0.25)


def plot(singles: dict, groups: dict, out: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(12, 8), constrained_layout=True)
    for ax, (key, axis, title) in zip(axes.flat, PANELS):
        for name, runs in groups.items():
            _group(ax, name, runs, key, axis)
        for name, rows in singles.items():
            _single(ax, name, rows, key, axis)
        ax.set_title(title)
        ax.set_xlabel(XLABEL[axis])
        ax.grid(alpha=0.3)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    if not handles:
        handles, labels = axes.flat[3].get_legend_handles_labels()
    if handles:
        # as many columns as fit the figure's width (long names, runs told apart by their settings: one)
        ncol = max(1, min(3, len(labels), 150 // max(len(x) for x in labels)))
        fig.legend(handles, labels, loc="outside lower center", ncol=ncol)
    fig.savefig(out, dpi=100)
    plt.close(fig)
