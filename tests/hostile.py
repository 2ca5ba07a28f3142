"""Hostile variants of a valid message: what an attacker or a broken peer might send. Every
variant is invalid by construction, so a receiver must reject each one (the fuzz tests and the
soak benchmark count any that gets through)."""
from __future__ import annotations

import lz4.block
import msgpack
import numpy as np

CHANGES = ("version", "kind", "shape", "dtype", "huge", "bomb", "extra", "payload")
EXPERIENCE_CHANGES = ("n_steps", "nan", "sequence", "first_seq")


def header(frames) -> dict:
    return msgpack.unpackb(frames[0], raw=False)


def rebuild(h: dict, payloads: list) -> list:
    return [msgpack.packb(h, use_bin_type=True)] + list(payloads)


def junk(rng, n: int = 4) -> list:
    """Random frames: 1 to n frames of up to 300 random bytes."""
    return [rng.bytes(int(rng.integers(0, 300))) for _ in range(int(rng.integers(1, n + 1)))]


def variants(good: list, wrong_kind: str = "weights") -> list:
    """(name, frames) for each way of breaking `good` (a valid message's frames). `wrong_kind`
    is a real kind the receiver must not take on this socket."""
    h0 = header(good)
    payloads = good[1:]
    out = [("empty", [b""]), ("junk", [b"\x00" * 3]), ("truncated_header", [good[0][:7]])]
    if payloads:
        out += [("no_arrays", good[:1]), ("missing_array", good[:-1])]
    changes = CHANGES + (EXPERIENCE_CHANGES if h0.get("kind") == "experience" else ())
    for change in changes:
        x = msgpack.unpackb(good[0], raw=False)
        p = list(payloads)
        arrays = x.get("arrays") or []
        if change == "version":
            x["v"] = 99
        elif change == "kind":
            x["kind"] = wrong_kind
        elif change == "extra":
            x["meta"]["__class__"] = {"py/object": "os.system"}
        elif not arrays:
            continue
        elif change == "shape":
            arrays[0][2] = [d + 1 for d in arrays[0][2]] or [2]
        elif change == "dtype":
            arrays[0][1] = "float64" if arrays[0][1] != "float64" else "uint8"
        elif change == "huge":
            arrays[0][2] = [2**31] * max(1, len(arrays[0][2]))
        elif change == "bomb":  # 1 kB of lz4 that would inflate to 3 GB
            arrays[0][2] = [50_000, 240, 256][:max(1, len(arrays[0][2]))] + [1] * max(0, len(arrays[0][2]) - 3)
            arrays[0][3] = "lz4"
            p[0] = lz4.block.compress(b"\x00" * 1_000_000, store_size=False)[:1000]
        elif change == "payload":  # a payload cut short
            p[0] = bytes(p[0])[: len(p[0]) // 2]
        elif change == "n_steps":
            x["meta"]["n_steps"] += 1
        elif change == "nan":
            names = [a[0] for a in arrays]
            i = names.index("rewards")
            p[i] = np.full(x["meta"]["n_steps"], np.nan, np.float32).tobytes()
            arrays[i][3] = "raw"
        elif change == "sequence":  # continues an episode nobody started
            x["meta"].update(first=False, seq=5)
        elif change == "first_seq":
            x["meta"]["seq"] = 3
        out.append((change, rebuild(x, p)))
    return out
