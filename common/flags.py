"""Command-line flags typed like the config: one `--section.field` flag per config field
(add_flags, flags_to_dict), and a command's own options as a dataclass of `opt(...)` fields
(add_options, read_options), each value checked like a config value."""
from __future__ import annotations

import dataclasses

from common.config import ConfigError, coerce, known_sections


def _add_field(group, flag: str, dest: str, f: dataclasses.Field) -> None:
    default = f.default if f.default is not dataclasses.MISSING else []
    help_ = f"{f.metadata['help']}" + ("" if f.metadata.get("required") else f" (default: {default!r})")
    kw = {"dest": dest, "default": None, "help": help_, "metavar": f.name.upper(), "required": bool(f.metadata.get("required"))}
    if isinstance(default, bool):  # `--flag` alone means true
        kw.update(type=_parse_bool, metavar="{true,false}", nargs="?", const=True)
    elif isinstance(default, list):
        kw.update(type=str, nargs="*")
    else:
        kw.update(type=type(default), choices=f.metadata.get("choices"))
        if kw["choices"]:
            kw.pop("metavar")
    group.add_argument(flag, **kw)


def add_flags(parser, sections=None) -> None:
    """One `--section.field` flag per config field (of every section this process knows,
    common.config.known_sections, unless named); help from the field's metadata."""
    known = known_sections()
    for section in sections or tuple(known):
        cls = known[section]
        group = parser.add_argument_group(f"[{section}]", (cls.__doc__ or "").strip())
        for f in dataclasses.fields(cls):
            _add_field(group, f"--{section}.{f.name}", f"{section}.{f.name}", f)


def add_options(parser, cls, title: str | None = None) -> None:
    """A command's own options, typed like the config: one `--field-name` flag per field of the
    dataclass `cls` (help, bounds and choices from its metadata); read them with read_options."""
    group = parser.add_argument_group(title or "options", (cls.__doc__ or "").strip()) if title else parser
    for f in dataclasses.fields(cls):
        _add_field(group, f"--{f.name.replace('_', '-')}", f"{cls.__name__}:{f.name}", f)


def read_options(ns, cls, **given):
    """The dataclass `cls` from parsed flags (add_options), each value checked like a config
    value; `given` fills fields from elsewhere (a positional argument). ConfigError names the
    flag to fix."""
    obj = cls()
    values = {f.name: vars(ns).get(f"{cls.__name__}:{f.name}") for f in dataclasses.fields(cls)}
    values.update({k: v for k, v in given.items() if v is not None})
    for f in dataclasses.fields(cls):
        flag = f"--{f.name.replace('_', '-')}"
        if values[f.name] is not None:
            setattr(obj, f.name, coerce(flag, f, values[f.name]))
        elif f.metadata.get("required"):
            raise ConfigError(f"{flag} is required")
    return obj


def _parse_bool(s: str) -> bool:
    if s.lower() in ("1", "true", "yes", "on"):
        return True
    if s.lower() in ("0", "false", "no", "off"):
        return False
    raise ValueError(s)


def flags_to_dict(ns) -> dict:
    out: dict = {}
    for key, value in vars(ns).items():
        if "." in key and value is not None:
            section, name = key.split(".", 1)
            out.setdefault(section, {})[name] = value
    return out


def layered(cfg, args):
    """cfg with args.config's TOML (if any) laid over it, then the flags parsed into args: the
    one order of config sources (defaults or a resumed run's < --config FILE.toml < flags)."""
    from common.config import load_toml, merge

    if getattr(args, "config", None):
        merge(cfg, load_toml(args.config), f"{args.config}: ")
    merge(cfg, flags_to_dict(args), "flag ")
    return cfg
