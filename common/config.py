"""Typed configuration: one dataclass per concern, thesis values as defaults.

Every field carries a one-line help that becomes its `--section.field` flag's `--help`.
Precedence: defaults < TOML file (`--config FILE`, sections named like the dataclasses of
common/sections.py) < command-line flags. The resolved config is written to the run directory
and reused on resume. Units: an *observation* is one agent step (one stack of `history` frames);
a *frame* (the thesis's "time step") is one rendered screen, `frame_skip` game tics.

Its parts: a section's machinery (common/section.py: opt fields, the Section base and its
freeze), the sections every run has (common/sections.py), reading and checking values, TOML and
JSON (common/config_read.py). This module keeps the Config made of sections and the registry of
sections: an algorithm's own hyperparameters are a section its folder registers
(register_section: learner/algos/dqn/config.py's [dqn], ...), so a process knows the sections of
the algorithms its plugins register (common/plugins.py) and only those. A Config holds the
sections known when it is made; `freeze` makes it read-only. Every name is importable from here.
"""
from __future__ import annotations

import dataclasses

from common import plugins
from common.config_read import coerce, from_known_fields, load_json, load_toml, merge
from common.section import READ_ONLY, ConfigError, FrozenList, Section, opt, values_of
from common.sections import (BUILT_IN, EVAL_EPSILON, EVAL_SEED, EnvConfig, GroupConfig, NetConfig, PolicyConfig,
                             RunConfig, ServiceConfig)

__all__ = ["BUILT_IN", "EVAL_EPSILON", "EVAL_SEED", "READ_ONLY", "Config", "ConfigError", "EnvConfig", "FrozenList",
           "GroupConfig", "NetConfig", "PolicyConfig", "RunConfig", "Section", "ServiceConfig", "coerce",
           "from_known_fields", "known_sections", "load_json", "load_toml", "merge", "opt", "register_section",
           "unregister_section", "values_of"]

_BEFORE_ALGORITHMS = ("env", "net")  # the algorithms' sections come after these (in --help and config.json)
_registered: dict = {}  # name -> section class, registered by the algorithms' folders and plugins


def register_section(name: str, cls) -> None:
    """Add a config section, an algorithm's own hyperparameters (its folder, or a plugin, does):
    `[name]` in a TOML file, `--name.field` flags, `cfg.name` of every Config made after. The
    class is a dataclass deriving from Section. Registering the same class again is a no-op."""
    if not name.isidentifier() or name.startswith("_") or hasattr(Config, name):
        raise ValueError(f"{name!r} cannot name a config section")
    if not (isinstance(cls, type) and issubclass(cls, Section) and dataclasses.is_dataclass(cls)):
        raise TypeError(f"section [{name}]: {cls!r} is not a dataclass deriving from common.config.Section")
    known = BUILT_IN.get(name) or _registered.get(name)
    if known is not None and known is not cls:
        raise ValueError(f"a config section [{name}] exists already")
    _registered[name] = cls


def unregister_section(name: str) -> None:
    """Undo register_section (a test's or a plugin's); the built-in sections stay."""
    if name in BUILT_IN:
        raise ValueError(f"[{name}] is a built-in section")
    _registered.pop(name, None)


def known_sections() -> dict:
    """Every section this process knows, name -> class, in their order: [env], [net], the
    algorithms' (their plugins loaded first), [run], [service], [policy], [group]."""
    plugins.load()
    first = {k: BUILT_IN[k] for k in _BEFORE_ALGORITHMS}
    return {**first, **_registered, **{k: v for k, v in BUILT_IN.items() if k not in first}}


class Config:
    """A run's settings: one section object per concern, each an attribute (cfg.env, cfg.dqn,
    ...). Its sections are those known when it is made (known_sections); a section object may
    be replaced by another of its class until the config is frozen."""

    def __init__(self, **given):
        known = known_sections()
        unknown = sorted(set(given) - set(known))
        if unknown:
            raise ConfigError(f"unknown section [{unknown[0]}]; known: {', '.join(known)}")
        object.__setattr__(self, "_frozen", False)
        object.__setattr__(self, "_sections", tuple(known))
        for name, cls in known.items():
            object.__setattr__(self, name, cls())
        for name, section in given.items():
            setattr(self, name, section)

    @property
    def sections(self) -> tuple:
        """The names of its sections, in order."""
        return self._sections

    @property
    def frozen(self) -> bool:
        return self._frozen

    def __setattr__(self, name: str, value) -> None:
        if self._frozen:
            raise ConfigError(f"{READ_ONLY}: [{name}] cannot be replaced (change a copy, Config.thawed_copy(), "
                              "before composing)")
        if name not in self._sections:
            raise AttributeError(f"a Config has no section {name!r}; it has {', '.join(self._sections)}")
        want = type(getattr(self, name))
        if type(value) is not want:
            raise TypeError(f"[{name}] must be a {want.__name__}, got {type(value).__name__}")
        object.__setattr__(self, name, value)

    def freeze(self) -> "Config":
        """Make it read-only: every section then refuses a new value with a ConfigError, and
        the config a new section object. Returns the config itself."""
        for name in self._sections:
            section = getattr(self, name)
            for f in dataclasses.fields(section):
                value = getattr(section, f.name)
                if isinstance(value, list) and not isinstance(value, FrozenList):
                    object.__setattr__(section, f.name, FrozenList(value))
            object.__setattr__(section, "_frozen", name)
        object.__setattr__(self, "_frozen", True)
        return self

    def thawed_copy(self) -> "Config":
        """A mutable copy, of the same sections and values (frozen or not, this one is left as it is)."""
        copy = Config.__new__(Config)
        object.__setattr__(copy, "_frozen", False)
        object.__setattr__(copy, "_sections", self._sections)
        for name in self._sections:
            section = getattr(self, name)
            object.__setattr__(copy, name, type(section)(**values_of(section)))
        return copy

    def to_dict(self) -> dict:
        return {name: values_of(getattr(self, name)) for name in self._sections}

    @classmethod
    def from_dict(cls, data: dict, only_known: bool = False) -> "Config":
        """only_known: sections this process does not know are left out (an evaluator of a run
        whose algorithm's plugin it lacks needs the game's sections only)."""
        cfg = cls()
        if only_known and isinstance(data, dict):
            data = {k: v for k, v in data.items() if k in cfg.sections}
        merge(cfg, data, "")
        return cfg

    def __eq__(self, other) -> bool:
        return isinstance(other, Config) and self.to_dict() == other.to_dict()

    __hash__ = None

    def __repr__(self) -> str:
        return f"Config({', '.join(f'{name}={getattr(self, name)!r}' for name in self._sections)})"

