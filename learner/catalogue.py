"""Every metric the system writes, collected from where each is declared (common/metric_names.py
says how), and docs/metrics.md made from them: `python -m learner.catalogue > docs/metrics.md`
writes the page again, and tests/test_metric_names.py fails while the page and this list differ.
"""
from __future__ import annotations

import sys

from common import actor_metrics
from common.metric_names import FAMILIES, Catalogue
from learner import actors, rank, wire
from learner.algos import registry
from learner.run import checkpoints, disk, epochs, metrics
from serving import hook


def catalogue() -> Catalogue:
    """The declarations of the learner's parts, of every registered algorithm, of the policy
    service, of the epochs' rows and of an actor supervisor's own endpoint."""
    algos = [m for a in registry.ALGORITHMS.values() for m in a.metrics]
    return Catalogue([*metrics.METRICS, *actors.METRICS, *wire.METRICS, *checkpoints.METRICS, *disk.METRICS, *rank.METRICS,
                      *hook.METRICS, *epochs.METRICS, *algos, *actor_metrics.METRICS])


INTRO = """# Metrics

What each figure the system writes means. The learner writes one **progress row** every
`--run.progress_interval_s` (2 s) to `metrics.jsonl`, TensorBoard (`tb/`) and, with
`--service.metrics_port`, Prometheus; a few of them make the progress line on stderr. It writes
one **epoch row** per epoch to `epochs.jsonl` and `epochs.csv` ([evaluation.md](evaluation.md)).
A figure with no value yet (no episode finished, no update made) is `null` and is left out of
Prometheus.

One family, one meaning: a name's prefix says where the figure comes from (the families below).
A name ending in `/<tag>` or `_<tag>` is a figure per tag (a reason tag of protos/PROTOCOL.md, a
button). Its Prometheus name is `doomfleet_`, the name with `_` for `/`, `_s` spelled
`_seconds` and `_mb` `_mebibytes`; a counter (a running total) ends in `_total`, and a figure
per tag is one metric labelled by its tag.

This page is made from the code's declarations (`learner/catalogue.py`): `python -m
learner.catalogue > docs/metrics.md` writes it again, and the tests fail while the two differ.
Runs written before these names (`charts/actors`, `rejected/<reason>`, ...) are read under
them by `doomfleet report`; each figure's older names are listed below.

## The progress line

    [1m40s] frames F (F/s) | obs O/BUDGET | epoch E/N | updates U (U/s) | episodes K score(100) S | ...

The elapsed time (`time/elapsed_s`), `run/frames` and `charts/frames_per_s`, `run/observations`
against `run/budget`, `run/epoch` + 1 of `run/epochs`, `run/updates` and `charts/updates_per_s`,
`run/episodes` and `charts/score_mean`; then for DQN `replay replay/size/replay/capacity | eps
charts/epsilon`, for A3C `entropy losses/entropy | value loss losses/value_loss`; then `weights
v` `run/weights_version` and `actors` `actors/live`.
"""

EPOCH_ROWS = """## Epoch rows (`epochs.jsonl`, `epochs.csv`)

Beside the `train/` and `eval/` figures below, an epoch's row holds `epoch`, `observations`,
`frames`, `updates` and `elapsed_s` (where training stood when the epoch ended),
`charts/epsilon`, `run/weights_version` and the newest `losses/...` at its end;
`epochs/epoch_0001.train.json` also names the epoch's checkpoint. `doomfleet evaluate --out FILE`
writes the same `eval/` figures (its `summary`) and every episode's.
"""


ACTOR_ENDPOINT = """## An actor's own endpoint (`doomfleet actor --health-port P`: `/metrics`)

Beside `/healthz` and `/readyz`, an actor supervisor serves its workers' own figures, the ones
each sends the learner in its heartbeat, so that a dashboard or an autoscaler can read an actor
without the learner: actors that wait on credit (`credit_wait`) are more than the learner takes
in.
"""


def markdown(cat: Catalogue | None = None) -> str:
    cat = cat or catalogue()
    out = [INTRO, "## Progress rows (`metrics.jsonl`, TensorBoard, Prometheus)\n"]
    for family in FAMILIES:
        if family.rows == "epoch":
            continue
        out.append(_section(family, cat, prometheus=True))
    out.append(EPOCH_ROWS)
    for family in FAMILIES:
        if family.rows == "epoch":
            out.append(_section(family, cat, prometheus=False))
    out.append(ACTOR_ENDPOINT)
    for family in FAMILIES:
        if family.rows == "actor":
            out.append(_section(family, cat, prometheus=True))
    return "\n".join(out)


def _section(family, cat: Catalogue, prometheus: bool) -> str:
    lines = [f"### `{family.prefix}/`: {family.title}", "", family.meaning[0].upper() + family.meaning[1:] + ".", ""]
    lines += ["| name | kind | Prometheus | what |" if prometheus else "| name | what |",
              "|---|---|---|---|" if prometheus else "|---|---|"]
    for m in cat.family(family.prefix):
        was = f" (was {', '.join(f'`{o}`' for o in m.old)})" if m.old else ""
        if prometheus:
            shown = m.prometheus + ("_total" if m.kind == "counter" else "") + (f"{{{m.tag}}}" if m.tag else "")
            lines.append(f"| `{m.name}` | {m.kind} | `{shown}` | {m.help}{was} |")
        else:
            lines.append(f"| `{m.name}` | {m.help}{was} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.stdout.write(markdown())
