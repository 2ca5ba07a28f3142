"""What a study has found, written in its folder after every trial: results.md (a line per
trial, best first; what `doomfleet study --show` prints) and best.toml (the preset with [set]
and the best trial's settings laid over it, a preset file like those in configs/)."""
from __future__ import annotations

import datetime
import json
import os

from common.config import load_toml
from common.files import atomic_write
from doomfleet.study.spec import Spec, nest


def best(study):
    """The best complete trial, or None."""
    done = [t for t in study.get_trials(deepcopy=False) if t.state.name == "COMPLETE" and t.value is not None]
    if not done:
        return None
    return (max if study.direction.name == "MAXIMIZE" else min)(done, key=lambda t: t.value)


def _v(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def table(spec: Spec, study) -> str:
    trials = study.get_trials(deepcopy=False)
    keys = [d.key for d in spec.space]
    top = best(study)
    lines = [f"Study `{spec.name}`: {sum(t.state.name in ('COMPLETE', 'PRUNED') for t in trials)} of {spec.trials} "
             f"trials finished; objective {spec.objective}, "
             f"{'mean of the last ' + str(spec.last_epochs) + ' epoch(s)' if spec.over == 'last' else 'mean over every epoch'}"
             f", {spec.direction}d; seed {spec.seed}.",
             "", f"Best: trial {top.number}, {top.value:.3f}" if top else "Best: none yet", "",
             "| trial | state | value | epochs | " + " | ".join(keys) + " | minutes | run |",
             "|---|---|---|---|" + "---|" * len(keys) + "---|---|"]
    order = {"COMPLETE": 0, "PRUNED": 1, "RUNNING": 2, "WAITING": 3, "FAIL": 4}
    sign = -1 if study.direction.name == "MAXIMIZE" else 1
    for t in sorted(trials, key=lambda t: (order.get(t.state.name, 5), sign * (t.value or 0.0), t.number)):
        minutes = ((t.datetime_complete - t.datetime_start).total_seconds() / 60
                   if t.datetime_complete and t.datetime_start else None)
        epochs = max(t.intermediate_values) if t.intermediate_values else 0
        note = f" (again: trial {t.user_attrs['retry_of']})" if "retry_of" in t.user_attrs else \
            " (the preset)" if t.user_attrs.get("the_preset") else ""
        lines.append(f"| {t.number}{note} | {t.state.name.lower()} | {'' if t.value is None else f'{t.value:.3f}'} | "
                     f"{epochs} | " + " | ".join(_v(t.params.get(k, '')) for k in keys) +
                     f" | {'' if minutes is None else f'{minutes:.1f}'} | {t.user_attrs.get('run_dir', '')} |")
    return "\n".join(lines)


def toml_text(tables: dict) -> str:
    """Sections of scalars (and lists of them) as TOML."""
    out = []
    for section, values in tables.items():
        out.append(f"\n[{section}]")
        for k, v in values.items():
            out.append(f"{k} = {json.dumps(v)}")
    return "\n".join(out) + "\n"


def best_preset(spec: Spec, study) -> str | None:
    top = best(study)
    if top is None:
        return None
    tables = load_toml(spec.preset) if spec.preset else {}
    for section, values in nest({**spec.fixed, **top.params}).items():
        tables.setdefault(section, {}).update(values)
    head = [f"# The best of study {spec.name!r}: trial {top.number}, {spec.objective} {top.value:.3f} "
            f"({'mean of the last ' + str(spec.last_epochs) + ' epochs' if spec.over == 'last' else 'mean over every epoch'}, "
            f"seed {spec.seed}), of {len(study.trials)} trials; written "
            f"{datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC by `doomfleet study`.",
            f"# Over {os.path.basename(spec.preset) if spec.preset else 'the thesis defaults'}, with the study's [set] "
            f"and its search's draws: {', '.join(f'{k}={_v(v)}' for k, v in top.params.items())}.",
            "# One seed's figure: report it over seeds that took no part in the tuning, e.g.",
            "#   doomfleet train --config best.toml --seeds 3 --run.seed 101 --run-dir runs/best"]
    return "\n".join(head) + "\n" + toml_text(tables)


def write(spec: Spec, study, folder: str) -> None:
    """results.md and best.toml, each written whole (readable by all, as a preset file is)."""
    outputs = {"results.md": table(spec, study) + "\n", "best.toml": best_preset(spec, study)}
    for name, text in outputs.items():
        if text is not None:
            atomic_write(os.path.join(folder, name), text)
            os.chmod(os.path.join(folder, name), 0o644)
