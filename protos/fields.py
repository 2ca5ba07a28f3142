"""The checks of a header's fields against a kind's schema (protos/messages.py): types, ranges,
nested plain values within the limits. Whatever is wrong in a readable header is a
`bad_field` (or `missing_field`, `unknown_field`), so its sender can still be named."""
from __future__ import annotations

import math

from protos.errors import ProtocolError
from protos.messages import MAX_ID_BYTES, KindSpec, Limits

_U63, _U64 = 2**63, 2**64


_PLAIN = (type(None), bool, int, float, str, bytes)


class KeyedBadly(dict):
    """A map whose keys are not all strings, as the header decoder gives it: its string keys
    are kept (so a sender can still be named) and the schema check refuses it (`bad_field`)."""


def map_of(pairs: list) -> dict:
    if all(type(k) is str for k, _ in pairs):
        return dict(pairs)
    return KeyedBadly((k, v) for k, v in pairs if type(k) is str)


def check_plain(name: str, value, limits: Limits, depth: int = 0) -> None:
    """Nested metadata holds only plain msgpack values (no Timestamp or other extension), with
    string keys, strings and containers within the limits, nested at most 8 deep."""
    if depth > 8:
        raise ProtocolError("bad_field", f"{name} nests too deeply")
    if isinstance(value, (dict, list)) and len(value) > limits.max_container_len:
        raise ProtocolError("bad_field", f"{name} holds over {limits.max_container_len} entries")
    if isinstance(value, dict):
        if type(value) is KeyedBadly:
            raise ProtocolError("bad_field", f"{name} has a key that is not a string")
        for k, v in value.items():
            if len(k) > limits.max_str_len:
                raise ProtocolError("bad_field", f"{name} has a key over {limits.max_str_len} characters")
            check_plain(f"{name}.{k[:32]}", v, limits, depth + 1)
    elif isinstance(value, list):
        for v in value:
            check_plain(name, v, limits, depth + 1)
    elif type(value) not in _PLAIN:
        raise ProtocolError("bad_field", f"{name} holds a {type(value).__name__} (an extension type)")
    elif type(value) in (str, bytes) and len(value) > limits.max_str_len:
        raise ProtocolError("bad_field", f"{name} holds a {type(value).__name__} over {limits.max_str_len} long")


def _check_meta_value(name: str, kind_: str, value, limits: Limits):
    if kind_ == "uint":
        ok = type(value) is int and 0 <= value < _U64
        want = "an integer in [0, 2^64)"
    elif kind_ == "int":
        ok = type(value) is int and -_U63 <= value < _U63
        want = "an integer in [-2^63, 2^63)"
    elif kind_ == "float":
        ok = type(value) in (float, int) and math.isfinite(value)
        want = "a finite number"
    elif kind_ == "bool":
        ok = type(value) is bool
        want = "a boolean"
    elif kind_ == "str":
        ok = type(value) is str and len(value) <= limits.max_str_len
        want = f"a string of at most {limits.max_str_len} characters"
    elif kind_ == "id":
        ok = type(value) is str and 1 <= len(value.encode("utf-8", "replace")) <= MAX_ID_BYTES
        want = f"a string of 1 to {MAX_ID_BYTES} UTF-8 bytes (a ZeroMQ identity)"
    elif kind_ == "map":
        ok = isinstance(value, dict)
        want = "a map"
    elif kind_ == "list":
        ok = type(value) is list
        want = "a list"
    else:  # pragma: no cover - schema bug
        ok, want = False, kind_
    if not ok:
        raise ProtocolError("bad_field", f"{name} must be {want}, got {_describe(value)}")
    if kind_ in ("map", "list"):
        check_plain(name, value, limits)


def _describe(value) -> str:
    """What a refused value was, for the error's detail."""
    if type(value) is float:
        return repr(value)  # nan, inf
    if type(value) in (str, bytes):
        return f"a {type(value).__name__} of length {len(value)}"
    if type(value) is int:
        return f"the integer {value}" if abs(value) < 10**30 else "a huge integer"
    return f"a {type(value).__name__}"


def check_meta(spec: KindSpec, meta, limits: Limits) -> dict:
    if not isinstance(meta, dict):
        raise ProtocolError("bad_header", "meta is not a map")
    if type(meta) is KeyedBadly:
        raise ProtocolError("bad_field", "meta has a key that is not a string")
    for name, (kind_, required) in spec.meta.items():
        if name not in meta:
            if required:
                raise ProtocolError("missing_field", name)
            continue
        _check_meta_value(name, kind_, meta[name], limits)
    unknown = set(meta) - set(spec.meta)
    if unknown and spec.open:  # fields of a newer peer: still bounded like the rest, then dropped
        for name in unknown:
            check_plain(str(name)[:64], meta[name], limits)
        return {k: v for k, v in meta.items() if k in spec.meta}
    if unknown:
        raise ProtocolError("unknown_field", ", ".join(sorted(map(str, unknown)))[:200])
    return meta
