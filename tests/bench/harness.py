"""Benchmark harness: results as a table for people and one JSON line for tools.

The machine is shared and noisy: compare figures measured side by side in one run (ratios),
not absolute times across runs.
"""
from __future__ import annotations

import json
import os
import sys


def report(name: str, rows: list, ratios: dict | None = None) -> None:
    keys = list(dict.fromkeys(k for r in rows for k in r))
    width = {k: max(len(k), *(len(_fmt(r.get(k))) for r in rows)) for k in keys}
    print(f"\n== {name} ==")
    print("  ".join(k.ljust(width[k]) for k in keys))
    for r in rows:
        print("  ".join(_fmt(r.get(k)).ljust(width[k]) for k in keys))
    for k, v in (ratios or {}).items():
        print(f"{k}: {v:.3f}")
    print("JSON " + json.dumps({"bench": name, "rows": rows, "ratios": ratios or {}, "cpus": os.cpu_count()}))
    sys.stdout.flush()


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:,.1f}" if abs(v) >= 10 else f"{v:.3f}"
    return "" if v is None else str(v)


def run_ranks(target, size: int, args: tuple, timeout_s: float):
    """Start `size` processes (spawned) of target(rank, size, rendezvous, *args, out), meeting at
    a file rendezvous of their own, over gloo on loopback; returns the first thing one of them
    puts on `out` (rank 0's report), after they have ended (those still running are stopped)."""
    import multiprocessing as mp
    import tempfile

    os.environ.setdefault("GLOO_SOCKET_IFNAME", "lo")  # loopback only
    ctx = mp.get_context("spawn")
    out = ctx.Queue()
    with tempfile.TemporaryDirectory() as tmp:
        procs = [ctx.Process(target=target, args=(r, size, os.path.join(tmp, "rv"), *args, out)) for r in range(size)]
        try:
            for p in procs:
                p.start()
            got = out.get(timeout=timeout_s)
            for p in procs:
                p.join(60)
        finally:
            for p in procs:
                if p.is_alive():
                    p.terminate()
    return got
