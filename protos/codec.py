"""Encode and decode doomfleet messages as ZeroMQ multipart frames.

Frame 0 is a msgpack map (the header); frames 1..n carry the arrays' bytes, raw or as an lz4
block whose decompressed size is fixed by the declared dtype and shape. Decoding validates
everything before it allocates or returns anything and raises ProtocolError with a reason.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import lz4.block
import msgpack
import numpy as np

from protos.errors import ProtocolError
from protos.fields import check_meta, map_of
from protos.messages import (
    ACCEPTED_VERSIONS, DTYPES, KINDS_BY_VERSION, PROTOCOL_NAME, PROTOCOL_VERSION, KindSpec, Limits, newer, older,
)

_NAME = re.compile(r"^[A-Za-z0-9_.\-]{1,128}$")
_U63 = 2**63

__all__ = ["Message", "ProtocolError", "decode", "encode", "in_version"]


@dataclass
class Message:
    kind: str
    meta: dict
    arrays: dict = field(default_factory=dict)
    version: int = PROTOCOL_VERSION  # the version it was sent in (its meta is in this version's terms)


def encode(kind: str, meta: dict, arrays: dict | None = None, compress: bool = True,
           version: int = PROTOCOL_VERSION) -> list:
    """Return the multipart frames for one message; `meta` in this version's terms, sent as
    `version` says them (an older peer is answered in its own version). The sender is trusted
    to follow the schema, but the same checks as on receipt run here in debug use (see tests)."""
    arrays = arrays or {}
    descs, payloads = [], []
    for name, arr in arrays.items():
        arr = np.require(np.asarray(arr), requirements="C")  # keeps 0-d arrays 0-d
        dtype = arr.dtype.name
        if dtype == "bool":
            arr, dtype = arr.astype(np.uint8), "uint8"
        raw = arr.tobytes()
        if compress and len(raw) > 0:
            data, codec = lz4.block.compress(raw, store_size=False), "lz4"
            if len(data) >= len(raw):
                data, codec = raw, "raw"
        else:
            data, codec = raw, "raw"
        descs.append([name, dtype, list(arr.shape), codec])
        payloads.append(data)
    header = {"p": PROTOCOL_NAME, "v": version, "kind": kind, "meta": older(kind, meta, version), "arrays": descs}
    return [msgpack.packb(header, use_bin_type=True)] + payloads


def in_version(frames: list, version: int) -> list:
    """An encoded message's frames sent as `version` (the same array frames under another
    header), for a kind whose fields that version shares (a weights broadcast)."""
    header = msgpack.unpackb(_as_bytes(frames[0]), raw=False)
    if header["v"] == version:
        return frames
    header.update(v=version, meta=older(header["kind"], header["meta"], version))
    return [msgpack.packb(header, use_bin_type=True)] + list(frames[1:])


def _as_bytes(frame) -> bytes:
    if isinstance(frame, bytes):
        return frame
    if isinstance(frame, (bytearray, memoryview)):
        return bytes(frame)
    if hasattr(frame, "bytes"):  # zmq.Frame
        return frame.bytes
    raise ProtocolError("bad_frame", f"frame of type {type(frame).__name__}")


def _unpack_header(frame: bytes, limits: Limits) -> dict:
    """The header as sent. Extension types, maps with other keys than strings and containers
    over the limit come back as they are, for the schema to refuse as `bad_field` (the sender
    can still be named and answered); the frame's own bound keeps them small."""
    if len(frame) > limits.max_header_bytes:
        raise ProtocolError("oversized", f"header of {len(frame)} bytes")
    try:
        header = msgpack.unpackb(
            frame, raw=False, strict_map_key=False, object_pairs_hook=map_of, use_list=True, timestamp=0,
            max_str_len=limits.max_header_bytes, max_bin_len=limits.max_header_bytes,
            max_array_len=limits.max_header_bytes, max_map_len=limits.max_header_bytes,
        )
    except Exception as e:  # msgpack raises several types for garbage
        raise ProtocolError("bad_header", f"not msgpack ({type(e).__name__})") from None
    if type(header) is not dict:
        raise ProtocolError("bad_header", "header is not a map with string keys")
    return header


def sender_of(frame0, limits: Limits = Limits()) -> str:
    """The actor_id a message's header names, read without checking anything else ("" when it
    names none or the header is unreadable): a learner that decodes on several threads keeps
    each sender's messages on one of them, so they stay in order."""
    try:
        meta = _unpack_header(_as_bytes(frame0), limits).get("meta")
    except ProtocolError:
        return ""
    sender = meta.get("actor_id") if isinstance(meta, dict) else None
    return sender if isinstance(sender, str) else ""


def _check_desc(desc, limits: Limits):
    if not (isinstance(desc, list) and len(desc) == 4):
        raise ProtocolError("bad_array", "descriptor must be [name, dtype, shape, codec]")
    name, dtype, shape, codec = desc
    if type(name) is not str or not _NAME.match(name):
        raise ProtocolError("bad_array", "bad array name")
    if dtype not in DTYPES:
        raise ProtocolError("bad_dtype", f"{name}: {dtype!r}")
    if (not isinstance(shape, list) or len(shape) > limits.max_ndim
            or not all(type(d) is int and 0 <= d < _U63 for d in shape)):
        raise ProtocolError("bad_shape", f"{name}: {shape!r}"[:200])
    if codec not in ("raw", "lz4"):
        raise ProtocolError("bad_codec", f"{name}: {codec!r}")
    return name, dtype, tuple(shape), codec


def _bind_shapes(spec: KindSpec, meta: dict, descs: dict):
    """Check declared shapes against the schema's symbols."""
    bound: dict = {}
    for name, aspec in spec.arrays.items():
        if name not in descs:
            if aspec.required:
                raise ProtocolError("missing_array", name)
            continue
        _, dtype, shape, _ = descs[name]
        if dtype != aspec.dtype:
            raise ProtocolError("bad_dtype", f"{name} must be {aspec.dtype}, got {dtype}")
        if len(shape) != len(aspec.shape):
            raise ProtocolError("bad_shape", f"{name} must have {len(aspec.shape)} dims")
        for dim, sym in zip(shape, aspec.shape):
            if isinstance(sym, int):
                want = sym
            elif sym in spec.meta and type(meta.get(sym)) is int:
                want = meta[sym]
            else:
                want = bound.setdefault(sym, dim)
            if dim != want:
                raise ProtocolError("bad_shape", f"{name}: dim {sym} is {dim}, expected {want}")
    if spec.free_arrays_dtype is None:
        extra = set(descs) - set(spec.arrays)
        if extra:
            raise ProtocolError("unknown_array", ", ".join(sorted(extra))[:200])
    else:
        for name, (_, dtype, _, _) in descs.items():
            if dtype != spec.free_arrays_dtype:
                raise ProtocolError("bad_dtype", f"{name} must be {spec.free_arrays_dtype}")
    return bound


def decode(frames, limits: Limits = Limits(), expect: str | tuple | None = None) -> Message:
    """Decode and validate a multipart message. `expect` restricts the accepted kinds. A
    version-2 message comes back with its meta in version 3's terms (Message.version says 2)."""
    if not isinstance(frames, (list, tuple)) or len(frames) < 1:
        raise ProtocolError("empty", "no frames")
    frames = [_as_bytes(f) for f in frames]
    header = _unpack_header(frames[0], limits)
    try:
        return _decode(header, frames, limits, expect)
    except ProtocolError as e:
        e.header = header
        raise


def _decode(header: dict, frames: list, limits: Limits, expect) -> Message:
    if header.get("p") != PROTOCOL_NAME:
        raise ProtocolError("bad_header", "not a doomfleet message")
    version = header.get("v")
    if type(version) is not int or version not in ACCEPTED_VERSIONS:
        raise ProtocolError("wrong_version", f"got {header.get('v')!r}, speak {PROTOCOL_VERSION} "
                            f"(and read {', '.join(map(str, ACCEPTED_VERSIONS))})")
    kinds = KINDS_BY_VERSION[version]
    kind = header.get("kind")
    if type(kind) is not str or kind not in kinds:
        raise ProtocolError("unknown_kind", repr(kind)[:64])
    if expect is not None and kind not in ((expect,) if isinstance(expect, str) else expect):
        raise ProtocolError("unexpected_kind", kind)
    spec = kinds[kind]
    meta = newer(kind, check_meta(spec, header.get("meta"), limits), version)
    raw_descs = header.get("arrays", [])
    if not isinstance(raw_descs, list) or len(raw_descs) > limits.max_arrays:
        raise ProtocolError("bad_array", "arrays must be a short list")
    if len(raw_descs) != len(frames) - 1:
        raise ProtocolError("frame_count", f"{len(raw_descs)} arrays declared, {len(frames) - 1} sent")
    descs, total = {}, 0
    for d in raw_descs:
        name, dtype, shape, codec = _check_desc(d, limits)
        if name in descs:
            raise ProtocolError("bad_array", f"duplicate array {name}")
        nbytes = math.prod(shape) * np.dtype(dtype).itemsize
        if nbytes > limits.max_array_bytes:
            raise ProtocolError("oversized", f"{name} declares {nbytes} bytes")
        total += nbytes
        if total > limits.max_message_bytes:
            raise ProtocolError("oversized", f"message declares {total} bytes")
        descs[name] = (name, dtype, shape, codec)
    _bind_shapes(spec, meta, descs)
    arrays = {}
    for (name, dtype, shape, codec), payload in zip(descs.values(), frames[1:]):
        nbytes = math.prod(shape) * np.dtype(dtype).itemsize
        if codec == "lz4":
            if nbytes == 0:
                raise ProtocolError("bad_codec", f"{name}: lz4 on an empty array")
            try:
                # The decompressed size comes from the declared shape, already bounded above:
                # an lz4 bomb cannot make us allocate more.
                data = lz4.block.decompress(payload, uncompressed_size=nbytes)
            except Exception:
                raise ProtocolError("bad_payload", f"{name}: lz4 block does not decompress") from None
        else:
            data = payload
        if len(data) != nbytes:
            raise ProtocolError("bad_payload", f"{name}: {len(data)} bytes, shape needs {nbytes}")
        arrays[name] = np.frombuffer(data, dtype=dtype).reshape(shape)
    return Message(kind, meta, arrays, version)
