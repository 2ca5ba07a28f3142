"""Reading settings: a value checked against its field (type, bounds, choices), a nested dict
(a TOML file's, a config.json's, the flags') applied onto a Config, a peer's dataclass taken from
the fields it knows, and TOML and JSON files read with errors that name the file."""
from __future__ import annotations

import dataclasses
import json
from common.section import ConfigError

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib


def coerce(name: str, f: dataclasses.Field, value):
    want = type(f.default) if f.default is not dataclasses.MISSING else list
    if want is float and type(value) is int:
        value = float(value)
    if type(value) is not want:
        raise ConfigError(f"{name} must be {want.__name__}, got {value!r}")
    if want is list and not all(type(v) is str for v in value):
        raise ConfigError(f"{name} must be a list of strings, got {value!r}")
    lo, hi = f.metadata.get("min"), f.metadata.get("max")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        span = f"at least {lo}" if hi is None else f"between {lo} and {hi}"
        raise ConfigError(f"{name} must be {span}, got {value!r}")
    choices = f.metadata.get("choices")
    if choices and value not in choices:
        raise ConfigError(f"{name} must be one of {', '.join(choices)}, got {value!r}")
    return value


def merge(cfg, data: dict, origin: str) -> None:
    """Apply a nested dict onto cfg (a common.config.Config: not imported here, which imports
    this), rejecting unknown sections, keys and wrong types."""
    if not isinstance(data, dict):
        raise ConfigError(f"{origin or 'config'}: expected a table of sections")
    for section, values in data.items():
        if section not in cfg.sections:
            raise ConfigError(f"{origin}unknown section [{section}]; known: {', '.join(cfg.sections)}")
        obj = getattr(cfg, section)
        if not isinstance(values, dict):
            raise ConfigError(f"{origin}[{section}] must be a table")
        fields = {f.name: f for f in dataclasses.fields(obj)}
        for key, value in values.items():
            if key not in fields:
                raise ConfigError(f"{origin}unknown key {section}.{key}; known: {', '.join(fields)}")
            setattr(obj, key, coerce(f"{section}.{key}", fields[key], value))


def from_known_fields(cls, data: dict, origin: str):
    """(an instance of the dataclass `cls` from the fields of `data` it knows, each checked like
    a config value, names of the fields it does not know). A newer peer's additions are thus
    ignored rather than fatal; a known field with a bad value is still a ConfigError."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    obj = cls()
    for key, value in data.items():
        if key in fields:
            setattr(obj, key, coerce(f"{origin}{key}", fields[key], value))
    return obj, sorted(str(k)[:64] for k in data if k not in fields)


def load_toml(path: str) -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except OSError as e:
        raise ConfigError(f"cannot read config file {path}: {e.strerror}") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"config file {path} is not valid TOML: {e}") from None


def load_json(path: str) -> dict:
    try:
        with open(path) as fh:
            return json.load(fh)
    except OSError as e:
        raise ConfigError(f"cannot read {path}: {e.strerror}") from None
    except ValueError as e:
        raise ConfigError(f"{path} is not valid JSON: {e}") from None
