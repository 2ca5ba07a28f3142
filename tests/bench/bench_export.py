"""An exported agent's act latency (p50, p99) and observations/s at batch 1 and 64: ONNX on
onnxruntime (doomfleet_client.LocalPolicy) beside the torch policy (the acting rule an actor
runs), in one process, alternating round by round, for each head on the thesis's DeathMatch
inputs (6 x 60 x 80 stacks, 7 actions). Both on one thread, as an actor acts.

    python tests/bench/bench_export.py --calls 300 --rounds 3
"""
from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import tempfile
import time

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(__file__))
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))
from harness import report  # noqa: E402

from common.acting import acting_for  # noqa: E402
from common.config import Config  # noqa: E402
from common.files import write_json  # noqa: E402
from common.networks import build_network  # noqa: E402
from common.scenario import obs_spec  # noqa: E402
from doomfleet.onnx_model import export_spec, to_onnx  # noqa: E402
from doomfleet_client.local import LocalPolicy  # noqa: E402

HEADS = {"q": {}, "dueling": {}, "lstm_actor_critic": {"lstm_size": 256}}


def folder_for(head: str, tmp: str) -> tuple:
    """(an exported folder of an untrained `head` network, its torch acting rule)."""
    cfg = Config()
    spec = obs_spec(cfg.env)
    net = {"arch": "mnih2013", "head": head, "history": spec.history, "height": spec.height, "width": spec.width,
           "n_actions": spec.n_actions, **HEADS[head]}
    model = build_network(net).eval()
    ex = export_spec(net)
    out = os.path.join(tmp, head)
    os.makedirs(out)
    with open(os.path.join(out, "model.onnx"), "wb") as fh:
        fh.write(to_onnx(model, net, ex))
    write_json(os.path.join(out, "config.json"), {
        "format": "doomfleet-export", "format_version": 1, "acting": ex["acting"], "outputs": list(ex["outputs"]),
        "state": [{"name": n, "size": HEADS[head]["lstm_size"]} for n in ex["state"]],
        "obs": {k: net[k] for k in ("history", "height", "width")}, "n_actions": net["n_actions"],
        "action_names": [str(i) for i in range(net["n_actions"])], "env": dataclasses.asdict(cfg.env)})
    return out, acting_for(net, 0, model), (spec.history, spec.height, spec.width)


def timed(call, calls: int) -> list:
    out = []
    for _ in range(calls):
        t = time.perf_counter()
        call()
        out.append(time.perf_counter() - t)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--calls", type=int, default=300, help="calls per batch size, side and round")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--heads", nargs="+", default=list(HEADS), choices=list(HEADS))
    args = ap.parse_args()
    torch.set_num_threads(1)
    rows, ratios = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        for head in args.heads:
            folder, rule, shape = folder_for(head, tmp)
            local = LocalPolicy(folder, threads=1)
            rng = np.random.default_rng(0)
            for batch in (1, 64):
                stacks = rng.integers(0, 256, (batch, *shape), dtype=np.uint8)
                state = rule.initial_state(batch)
                sides = {"torch": lambda: rule.step(stacks, state, epsilon=0.0),
                         "onnx": lambda: local.act_batch(stacks)}
                times = {k: [] for k in sides}
                for _ in range(args.rounds):
                    for side, call in sides.items():
                        timed(call, 5)  # warm
                        times[side] += timed(call, args.calls)
                for side, t in times.items():
                    t = np.asarray(t)
                    rows.append({"head": head, "batch": batch, "side": side, "p50_ms": float(np.median(t) * 1e3),
                                 "p99_ms": float(np.percentile(t, 99) * 1e3), "obs_per_s": batch / float(t.mean())})
                ratios[f"{head} batch {batch}: onnx obs/s over torch's"] = rows[-1]["obs_per_s"] / rows[-2]["obs_per_s"]
    report("export: act latency, ONNX (onnxruntime) beside torch", rows, ratios)


if __name__ == "__main__":
    main()
