"""Plugins: modules that register what an algorithm adds to every process of a run (its config
section, its network heads and their acting rules, and in the learner its record), so that no
other module needs to know the algorithm by name.

A plugin is named by an entry point of the group `doomfleet.plugins` (in an installed package's
pyproject.toml; the built-in algorithms are doomfleet's own entry points) or by the environment
variable DOOMFLEET_PLUGINS, a comma-separated list. Each entry is `module` or `module:function`,
an entry point's syntax: loading it imports the module and calls the function if one is named.
What a plugin registers is its own business: common.config.register_section,
common.networks.register_head, learner.algos.registry.register.

A process loads its plugins once, the first time it needs what they register: when it makes
its first config (common.config.known_sections), or meets a head or an algorithm it does not
know. Actors, evaluators and the policy service thus build a plugin's head without being told
of it. Nothing that arrives on a socket names a module: a welcome names a head, which the
actor's plugins registered, or which it refuses.
"""
from __future__ import annotations

import importlib
import os
from importlib import metadata

GROUP = "doomfleet.plugins"
ENV = "DOOMFLEET_PLUGINS"

_loaded: dict[str, object] = {}  # entry -> what loading it gave (a module, or its function's result)
_installed: list | None = None  # the entry points' values, read once per process
_loading = False


class PluginError(ValueError):
    """A plugin entry that cannot be loaded; the message names it and why."""


def entries() -> list[str]:
    """This process's plugin entries: the installed ones, then DOOMFLEET_PLUGINS's, each once."""
    global _installed
    if _installed is None:
        # every distribution's, not only the first of each name: a stale doomfleet.egg-info in
        # a checkout (the current folder comes first on sys.path) would hide the installed ones
        _installed = [ep.value for dist in metadata.distributions() for ep in dist.entry_points if ep.group == GROUP]
    named = [e.strip() for e in os.environ.get(ENV, "").split(",") if e.strip()]
    return list(dict.fromkeys(_installed + named))


def load() -> list[str]:
    """Load every entry not loaded yet (cheap once they are: call it as often as needed);
    returns the entries loaded by this call. PluginError names one that fails."""
    global _loading
    if _loading:  # a plugin that, while it loads, asks for something plugins register
        return []
    _loading = True
    try:
        new = [e for e in entries() if e not in _loaded]
        for entry in new:
            _loaded[entry] = _load(entry)
        return new
    finally:
        _loading = False


def use(names) -> list[str]:
    """Add plugin entries (a command's --plugin flags): into DOOMFLEET_PLUGINS, so that the
    processes this one starts (actors, evaluators) load them too, and loaded here now."""
    names = [n.strip() for n in names if n and n.strip()]
    if names:
        os.environ[ENV] = ",".join(dict.fromkeys([e for e in os.environ.get(ENV, "").split(",") if e] + names))
    return load()


def loaded() -> tuple:
    """The entries loaded so far in this process."""
    return tuple(_loaded)


def _load(entry: str):
    module, _, attr = entry.partition(":")
    try:
        obj = importlib.import_module(module.strip())
        if attr:
            for part in attr.strip().split("."):
                obj = getattr(obj, part)
            if not callable(obj):
                raise TypeError(f"{attr} is not a function")
            obj = obj()
    except Exception as e:  # noqa: BLE001 - whatever a plugin raises, say which one it was
        raise PluginError(f"plugin {entry!r} (from {ENV} or a {GROUP} entry point) cannot be loaded: "
                          f"{type(e).__name__}: {e}") from e
    return obj
