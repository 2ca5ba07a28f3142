"""A study file: a search space laid over a preset, and what a trial is scored by.

    [study]
    name = "basic-dqn"              # the study's name (default: the file's name)
    preset = "../configs/basic.toml"  # every trial's settings start here (a path from this file)
    trials = 8                      # trials to finish, over every worker
    objective = "eval/score_mean"   # an epoch row's figure (docs/metrics.md, the eval family)
    over = "last"                   # "last": the mean of its last `last_epochs` epochs; "auc": of every epoch
    last_epochs = 2
    direction = "maximize"
    seed = 1                        # the training seed of every trial: report the best on others
    pruner = "median"               # Optuna's MedianPruner on each epoch's figure, or "none"
    startup_trials = 3              # trials finished before any is pruned
    sampler = "tpe"                 # or "random"
    sampler_seed = 0                # each worker's sampler: this seed and the worker's identity
    workers = 0                     # `doomfleet train --workers` of each trial (0: its default)
    preset_first = true             # trial 0 is the preset itself (its values of the searched settings)

    [set]                           # the same for every trial, over the preset (a screening budget)
    run.epochs = 3

    [search]                        # what each trial draws
    dqn.lr = {log = [1e-4, 1e-3]}
    dqn.batch_size = {choices = [32, 64]}
    env.action_repeat = {int = [1, 4]}
    a3c.entropy_beta = {float = [0.001, 0.05]}

Every key names a setting of `doomfleet train` (section.field), checked against the settings
and their ranges before anything runs.
"""
from __future__ import annotations

import json
import os
import tomllib
from dataclasses import dataclass, field

from common.config import Config, ConfigError, load_toml, merge

KINDS = ("log", "float", "int", "choices")
STUDY_KEYS = {"name", "preset", "trials", "objective", "over", "last_epochs", "direction", "seed", "pruner",
              "startup_trials", "sampler", "sampler_seed", "workers", "preset_first"}


@dataclass(frozen=True)
class Dimension:
    key: str  # section.field
    kind: str  # one of KINDS
    low: float | int | None = None
    high: float | int | None = None
    choices: tuple = ()

    def draw(self, trial):
        """This dimension's value for an Optuna trial (an enqueued trial gets its own back)."""
        if self.kind == "choices":
            return trial.suggest_categorical(self.key, list(self.choices))
        if self.kind == "int":
            return trial.suggest_int(self.key, int(self.low), int(self.high))
        return trial.suggest_float(self.key, float(self.low), float(self.high), log=self.kind == "log")


@dataclass(frozen=True)
class Spec:
    name: str
    preset: str  # an absolute path, or "" for the thesis's defaults
    trials: int
    objective: str
    over: str
    last_epochs: int
    direction: str
    seed: int
    pruner: str
    startup_trials: int
    sampler: str
    sampler_seed: int
    workers: int
    preset_first: bool = True
    fixed: dict = field(default_factory=dict)  # section.field -> value, every trial
    space: tuple = ()  # Dimensions
    text: str = ""  # the study file as written (kept in the storage, for workers that join)
    folder: str = ""  # where the study file was: its preset path is from there

    def identity(self, preset_text: str | None = None) -> str:
        """What makes two study files the same study: everything but the name and the number of
        trials (a study carried on with more trials is the same study), the preset by its
        settings (`preset_text`: the one kept in the storage, else the file's now)."""
        preset = preset_text or ""
        if preset_text is None and self.preset:
            with open(self.preset) as fh:
                preset = fh.read()
        fields = {k: v for k, v in self.__dict__.items() if k not in ("name", "trials", "text", "folder", "preset")}
        settings = tomllib.loads(preset) if preset else {}  # its settings: a comment edited changes nothing
        return json.dumps({**fields, "space": [d.__dict__ for d in self.space], "preset": settings}, sort_keys=True,
                          default=list)

    def settings(self) -> Config:
        """The preset with [set] laid over it: every trial's starting point."""
        cfg = Config()
        if self.preset:
            merge(cfg, load_toml(self.preset), f"{self.preset}: ")
        merge(cfg, nest(self.fixed), "[set] ")
        return cfg


def preset_values(spec: Spec) -> dict | None:
    """The preset's own values (with [set]) of the searched settings, or None where one lies
    outside its dimension (the search cannot draw it)."""
    cfg, out = spec.settings(), {}
    for d in spec.space:
        section, _, name = d.key.partition(".")
        v = getattr(getattr(cfg, section), name)
        if (d.choices and v not in d.choices) or (not d.choices and not d.low <= v <= d.high):
            return None
        out[d.key] = v
    return out


def flatten(table: dict, prefix: str = "") -> dict:
    """{'dqn': {'lr': x}} -> {'dqn.lr': x}; a value table of the search ({log = [...]}) is a leaf."""
    out = {}
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and not (set(v) & set(KINDS)):
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def nest(flat: dict) -> dict:
    out: dict = {}
    for key, v in flat.items():
        section, _, name = key.partition(".")
        out.setdefault(section, {})[name] = v
    return out


def _dimension(key: str, rule) -> Dimension:
    if not isinstance(rule, dict) or len(rule) != 1 or next(iter(rule)) not in KINDS:
        raise ConfigError(f"[search] {key}: expected one of {{log = [low, high]}}, {{float = [low, high]}}, "
                          f"{{int = [low, high]}} or {{choices = [a, b, ...]}}, not {rule!r}")
    kind, v = next(iter(rule.items()))
    if kind == "choices":
        if not isinstance(v, list) or not v or len(v) != len({repr(x) for x in v}):
            raise ConfigError(f"[search] {key}: choices must be a list of distinct values")
        return Dimension(key, kind, choices=tuple(v))
    if not (isinstance(v, list) and len(v) == 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                          for x in v) and v[0] < v[1]):
        raise ConfigError(f"[search] {key}: {kind} needs [low, high] with low < high, not {v!r}")
    if kind == "log" and v[0] <= 0:
        raise ConfigError(f"[search] {key}: a log range must be above 0")
    if kind == "int" and not all(isinstance(x, int) for x in v):
        raise ConfigError(f"[search] {key}: an int range needs whole numbers")
    return Dimension(key, kind, low=v[0], high=v[1])


def _check_against_settings(spec: Spec) -> None:
    """Every dimension's ends (or choices) are values its setting takes, over the preset and [set]."""
    base = spec.settings()
    for d in spec.space:
        for value in (d.choices or (d.low, d.high)):
            cfg = Config.from_dict(base.to_dict())
            merge(cfg, nest({d.key: value}), "[search] ")
    if spec.objective.split("/")[0] not in ("eval", "train"):
        raise ConfigError(f"[study] objective {spec.objective!r}: name an epoch row's figure, "
                          "such as eval/score_mean or eval/kills_mean")


def parse(text: str, name: str = "study", folder: str = ".", preset: str | None = None) -> Spec:
    """A Spec from a study file's text (ConfigError saying what to fix); `preset`: the preset's
    path, where it is not the study file's own (a worker that joined keeps a copy)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"the study file is not valid TOML: {e}") from None
    unknown = set(data) - {"study", "set", "search"}
    if unknown:
        raise ConfigError(f"unknown table(s) {sorted(unknown)} in the study file: it holds [study], [set] and [search]")
    s = data.get("study", {})
    bad = set(s) - STUDY_KEYS
    if bad:
        raise ConfigError(f"[study] does not know {sorted(bad)}; it knows {sorted(STUDY_KEYS)}")
    space = tuple(_dimension(k, v) for k, v in flatten(data.get("search", {})).items())
    if not space:
        raise ConfigError("[search] names nothing to search: add e.g. dqn.lr = {log = [1e-4, 1e-3]}")
    if preset is None:
        preset = os.path.normpath(os.path.join(folder, s["preset"])) if s.get("preset") else ""
    spec = Spec(name=str(s.get("name", name)), preset=preset,
                trials=int(s.get("trials", 8)), objective=str(s.get("objective", "eval/score_mean")),
                over=str(s.get("over", "last")), last_epochs=int(s.get("last_epochs", 1)),
                direction=str(s.get("direction", "maximize")), seed=int(s.get("seed", 1)),
                pruner=str(s.get("pruner", "median")), startup_trials=int(s.get("startup_trials", 3)),
                sampler=str(s.get("sampler", "tpe")), sampler_seed=int(s.get("sampler_seed", 0)),
                workers=int(s.get("workers", 0)), preset_first=bool(s.get("preset_first", True)), fixed=flatten(data.get("set", {})), space=space, text=text,
                folder=folder)
    for what, value, allowed in (("over", spec.over, ("last", "auc")), ("direction", spec.direction, ("maximize", "minimize")),
                                 ("pruner", spec.pruner, ("median", "none")), ("sampler", spec.sampler, ("tpe", "random"))):
        if value not in allowed:
            raise ConfigError(f"[study] {what} = {value!r}: one of {', '.join(allowed)}")
    if spec.trials < 1 or spec.last_epochs < 1 or spec.startup_trials < 0 or spec.workers < 0:
        raise ConfigError("[study] trials and last_epochs must be at least 1, startup_trials and workers at least 0")
    if spec.name != os.path.basename(spec.name) or spec.name in ("", ".", ".."):
        raise ConfigError(f"[study] name {spec.name!r}: a plain name (it names the study's folder)")
    _check_against_settings(spec)
    return spec


def read(path: str) -> Spec:
    try:
        with open(path) as fh:
            text = fh.read()
    except OSError as e:
        raise ConfigError(f"cannot read the study file {path}: {e.strerror}") from None
    return parse(text, os.path.splitext(os.path.basename(path))[0], os.path.dirname(os.path.abspath(path)))


def objective(spec: Spec, rows: list) -> float | None:
    """The trial's score from its epoch rows: the mean of spec.objective over its last
    `last_epochs` epochs ("last") or over every epoch ("auc"); None until the run's last epoch is in."""
    values = {r["epoch"]: r[spec.objective] for r in rows
              if isinstance(r.get("epoch"), int) and isinstance(r.get(spec.objective), (int, float))}
    epochs = spec.settings().run.epochs
    if epochs not in values:
        return None
    kept = [values[e] for e in sorted(values) if spec.over == "auc" or e > epochs - spec.last_epochs]
    return float(sum(kept) / len(kept))
