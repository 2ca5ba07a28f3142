"""Metric names, one meaning each. Every figure the system writes is declared once, beside the
code that writes it, as a `Metric` of one of the families below (a family is a name's prefix and
says where the figure comes from); the learner's catalogue (learner/catalogue.py) collects the
declarations, and the Prometheus names, docs/metrics.md and `doomfleet report`'s reading of
older runs all derive from them.

A name is `family/figure`; one that ends in `/<tag>` or `_<tag>` stands for a figure per tag (a
reason for a rejection, a button), e.g. `wire/rejected/<reason>`, `eval/action_<button>`. Its Prometheus name is `doomfleet_`, the
name with `_` for `/`, a unit suffix spelled out (`_s` -> `_seconds`, `_mb` -> `_mebibytes`),
and for a counter `_total`; a figure per tag is one labelled metric, `..._by_<tag>{tag="..."}`.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

PREFIX = "doomfleet_"


@dataclass(frozen=True)
class Family:
    prefix: str
    title: str
    meaning: str
    rows: str = "progress"  # progress: the learner's metrics rows (and Prometheus); epoch: epochs.jsonl only;
    # actor: an actor supervisor's own /metrics


FAMILIES = (
    Family("time", "Time", "the run's wall-clock time, across restarts"),
    Family("run", "The run's progress", "counts since the run began, across restarts (a learner group's: the "
           "group's, the same on every rank)"),
    Family("charts", "Charts", "what a researcher plots against the run's progress: training scores, speed, and "
           "the schedules the run follows (learning rate, exploration)"),
    Family("losses", "Losses", "the newest update's loss terms, per agent step of the update"),
    Family("offpolicy", "Off-policy", "how far the policy the actors acted with was from the learner's when it "
           "learned from them: versions of lag, log-ratios"),
    Family("replay", "Replay memory", "DQN's replay memory and its priorities"),
    Family("experience", "Experience", "what the learner's algorithm did with the experience it was given"),
    Family("device", "Device", "the learner's device: what crossed to it"),
    Family("actors", "Actors", "what the live actors report (those heard from within --service.actor_timeout_s)"),
    Family("wire", "Wire", "what crossed the sockets: bytes read, and every message refused, by whom and why"),
    Family("policy_service", "Policy service", "the policy service beside the learner (port P+3)"),
    Family("group", "Learner group", "a learner group's rank (--group.learners above 1): its own figures"),
    Family("train", "Epoch training", "the training episodes that ended during an epoch", rows="epoch"),
    Family("eval", "Epoch evaluation", "the evaluation of an epoch's frozen weights", rows="epoch"),
    Family("actor", "An actor's own endpoint", "what one actor supervisor serves at `/metrics` on its "
           "`--health-port`, per worker (the label `worker`: its index), for a dashboard or an autoscaler; "
           "a worker's counters start again at 0 when it is restarted", rows="actor"),
)
BY_PREFIX = {f.prefix: f for f in FAMILIES}
_TAG = re.compile(r"^(.*?)([/_])<([a-z_]+)>$")
_UNITS = (("_s", "_seconds"), ("_mb", "_mebibytes"))


@dataclass(frozen=True)
class Metric:
    name: str  # family/figure, or family/figure/<tag>
    help: str  # one line: what it counts or measures, in what unit
    kind: str = "gauge"  # counter: a running total (never goes down while a learner runs)
    old: tuple = ()  # the names it had in older runs' files (doomfleet report reads them)

    def __post_init__(self):
        if self.family not in BY_PREFIX:
            raise ValueError(f"metric {self.name}: no family {self.family!r}; families: {', '.join(BY_PREFIX)}")
        if self.kind not in ("gauge", "counter"):
            raise ValueError(f"metric {self.name}: kind must be gauge or counter, not {self.kind!r}")

    @property
    def family(self) -> str:
        return self.name.split("/", 1)[0]

    @property
    def tag(self) -> str | None:
        m = _TAG.match(self.name)
        return m.group(3) if m else None

    @property
    def stem(self) -> str:
        """The name without its `/<tag>`."""
        m = _TAG.match(self.name)
        return m.group(1) if m else self.name

    @property
    def head(self) -> str:
        """What a row's keys of a figure per tag start with (the stem and its separator)."""
        m = _TAG.match(self.name)
        return m.group(1) + m.group(2) if m else self.name

    @property
    def prometheus(self) -> str:
        """The name Prometheus shows (counters without the `_total` its client adds)."""
        base = self.stem.replace("/", "_")
        for short, long in _UNITS:
            if base.endswith(short):
                base = base[: -len(short)] + long
                break
        return PREFIX + base + (f"_by_{self.tag}" if self.tag else "")

    def prometheus_family(self):
        """An empty prometheus_client metric family of this metric's name, help, kind and label."""
        from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily

        kind = CounterMetricFamily if self.kind == "counter" else GaugeMetricFamily
        return kind(self.prometheus, self.help, labels=[self.tag] if self.tag else None)

    def matches(self, key: str) -> str | None:
        """The tag a row's key fills in (or "" for the name itself); None: not this metric's key."""
        if self.tag is None:
            return "" if key == self.name else None
        head = self.head
        return key[len(head):] if key.startswith(head) and len(key) > len(head) else None


def _head(name: str) -> str:
    m = _TAG.match(name)
    return m.group(1) + m.group(2) if m else name


class Catalogue:
    """Declared metrics by name, checked: every name once, every family known."""

    def __init__(self, metrics):
        self.metrics: dict = {}
        for m in metrics:
            if m.name in self.metrics and self.metrics[m.name] != m:
                raise ValueError(f"metric {m.name} is declared twice, differently")
            self.metrics[m.name] = m
        self._tagged = [m for m in self.metrics.values() if m.tag]
        self._old = {o: m.name for m in self.metrics.values() for o in m.old if not _TAG.match(o)}
        self._old_heads = [(_head(o), m.head) for m in self._tagged for o in m.old if _TAG.match(o)]

    def __iter__(self):
        return iter(self.metrics.values())

    def of(self, key: str) -> tuple:
        """(the Metric a row's key is, the tag it fills in), or (None, None)."""
        m = self.metrics.get(key)
        if m is not None:
            return m, ""
        for m in self._tagged:
            tag = m.matches(key)
            if tag is not None:
                return m, tag
        return None, None

    def family(self, prefix: str) -> list:
        return [m for m in self.metrics.values() if m.family == prefix]

    def renamed(self, row: dict) -> dict:
        """A row of an older run under today's names (a name it has already wins)."""
        out = {}
        for key, value in row.items():
            new = self._old.get(key)
            for old_head, head in self._old_heads if new is None else ():
                if key.startswith(old_head) and len(key) > len(old_head):
                    new = head + key[len(old_head):]
                    break
            out[key if new is None or new in row else new] = value
        return out
