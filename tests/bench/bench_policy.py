"""The policy service over loopback: latency of one `act` (p50/p99), and observations/s with
1, 4 and 16 concurrent client processes with and without dynamic batching, beside the bare
forward pass of the same network (thesis DQN: mnih2013 on 6x60x80, 7 actions), in one run.

    python tests/bench/bench_policy.py --seconds 10
"""
from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from harness import report  # noqa: E402

NET = {"arch": "mnih2013", "head": "q", "history": 6, "height": 60, "width": 80, "n_actions": 7}


def make_checkpoint(folder: str) -> str:
    import torch

    from common import checkpoint
    from common.config import Config
    from common.networks import build_network

    with open(os.path.join(folder, "config.json"), "w") as fh:
        json.dump(Config().to_dict(), fh)  # deathmatch, the thesis's preprocessing
    torch.manual_seed(0)
    model = build_network(NET)
    return checkpoint.save(os.path.join(folder, "checkpoints"), "ckpt_1.pt",
                           {"algo": {"online": model.state_dict()}, "algo_name": "dqn", "net": NET, "policy_key": "online"})


def bare_forward(seconds: float) -> dict:
    import torch

    from common.networks import build_network

    torch.set_num_threads(1)
    model = build_network(NET).eval()
    out = {}
    for n in (1, 16):
        x = torch.randint(0, 255, (n, 6, 60, 80), dtype=torch.uint8)
        count, t0 = 0, time.perf_counter()
        with torch.inference_mode():
            while time.perf_counter() - t0 < seconds / 2:
                model(x)
                count += 1
        dt = time.perf_counter() - t0
        out[f"bare_forward_batch{n}_us"] = dt / count * 1e6
        out[f"bare_obs_per_s_batch{n}"] = count * n / dt
    return out


def _client(addr: str, seconds: float, q) -> None:
    from doomfleet_client import PolicyClient

    obs = np.random.default_rng(os.getpid()).integers(0, 255, (6, 60, 80), dtype=np.uint8)
    with PolicyClient(addr, timeout_s=10) as c:
        c.act(obs)
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            c.act(obs)
            n += 1
        q.put(n / (time.perf_counter() - t0))


def latency(addr: str, calls: int) -> dict:
    from doomfleet_client import PolicyClient

    obs = np.zeros((6, 60, 80), np.uint8)
    with PolicyClient(addr) as c:
        for _ in range(50):
            c.act(obs)
        t = []
        for _ in range(calls):
            t0 = time.perf_counter()
            c.act(obs)
            t.append(time.perf_counter() - t0)
    p50, p99 = np.percentile(np.array(t) * 1e3, [50, 99])
    return {"act_p50_ms": float(p50), "act_p99_ms": float(p99)}


def throughput(addr: str, clients: int, seconds: float) -> float:
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    procs = [ctx.Process(target=_client, args=(addr, seconds, q)) for _ in range(clients)]
    for p in procs:
        p.start()
    total = sum(q.get(timeout=seconds + 120) for _ in procs)
    for p in procs:
        p.join()
    return total


def serve(ckpt: str, port: int, batching: bool) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "doomfleet.cli", "serve", ckpt, "--port", str(port)]
    p = subprocess.Popen(cmd + ([] if batching else ["--batching", "false"]), stderr=subprocess.PIPE, text=True)
    line = p.stderr.readline()
    if "serving" not in line:
        raise RuntimeError(line + p.stderr.read())
    return p


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=10)
    ap.add_argument("--calls", type=int, default=2000)
    ap.add_argument("--port", type=int, default=47800)
    args = ap.parse_args()
    folder = tempfile.mkdtemp(prefix="bench-policy-")
    ckpt = make_checkpoint(folder)
    addr = f"tcp://127.0.0.1:{args.port}"
    bare = bare_forward(args.seconds)
    rows = []
    for batching in (True, False):
        p = serve(ckpt, args.port, batching)
        try:
            row = {"dynamic_batching": batching, **latency(addr, args.calls)}
            for c in (1, 4, 16):
                row[f"obs_per_s_{c}_clients"] = throughput(addr, c, args.seconds)
        finally:
            p.terminate()
            _, err = p.communicate(timeout=30)
        # "answered N observations in M forward passes": the mean batch over the whole run
        words = err.split("answered ")[-1].split()
        row["mean_batch"] = int(words[0]) / max(int(words[3]), 1) if len(words) > 3 else None
        rows.append(row)
    on, off = rows
    report("policy service over loopback (DQN, 6x60x80, 7 actions)", rows, {
        "bare forward batch 1, us": bare["bare_forward_batch1_us"],
        "bare forward batch 16, us": bare["bare_forward_batch16_us"],
        "bare obs/s batch 1": bare["bare_obs_per_s_batch1"],
        "bare obs/s batch 16": bare["bare_obs_per_s_batch16"],
        "16 clients: batching on / off": on["obs_per_s_16_clients"] / off["obs_per_s_16_clients"],
        "1 client obs/s / bare batch-1 obs/s": on["obs_per_s_1_clients"] / bare["bare_obs_per_s_batch1"],
    })


if __name__ == "__main__":
    main()
