"""The learner's updates on each device this host has: the CPU, and every CUDA device torch
sees. For each: DQN updates per second at batch 32, 256 and 512 (sampled from a filled replay
as the learner samples it, the frame ring on the host or on the device, batches prefetched as
--run.prefetch auto does), and A3C decisions learned per second at 8, 32 and 64 rollouts of 16
steps; beside each, the bytes copied host -> device per update. The presets' shapes: 4 frames of
60x80 a stack, dueling double DQN with Adam, LSTM-A3C of 128 with V-trace.

    python tests/bench/bench_device.py                     # every device found, 3 s a cell
    python tests/bench/bench_device.py --devices cpu --seconds 2 --batches 32
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(__file__))
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))
from harness import report  # noqa: E402

from common.config import Config  # noqa: E402
from learner.algos.a3c.config import A3CConfig  # noqa: E402
from common.devices import enable_fast_math, resolve  # noqa: E402
from learner.algos.a3c.rollouts import Rollout  # noqa: E402
from learner.algos.a3c.trainer import A3C  # noqa: E402
from learner.algos.base import Progress  # noqa: E402
from learner.algos.dqn.trainer import DQNTrainer  # noqa: E402
from protos.experience import ObsSpec  # noqa: E402

NET = {"arch": "mnih2013", "history": 4, "height": 60, "width": 80, "n_actions": 8}
SPEC = ObsSpec(60, 80, 4, 1, 8)


def sync(device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def filled_trainer(device: str, batch: int, replay_device: str, amp: bool, transitions: int) -> DQNTrainer:
    """A DQN trainer whose replay holds `transitions` of one long synthetic episode (random
    frames; links for 3-step returns), ready to train without throttling."""
    cfg = Config()
    cfg.run.device, cfg.run.amp = device, amp
    d = cfg.dqn
    d.batch_size, d.optimizer, d.double, d.dueling, d.loss, d.n_step = batch, "adam", True, True, "huber", 3
    d.replay_capacity, d.learning_starts, d.replay_ratio, d.target_update_period = transitions, 1, 0.0, 1000
    d.replay_device = replay_device
    trainer = DQNTrainer(cfg, NET, SPEC, resolve(cfg.run.device))
    replay, rng = trainer.replay, np.random.default_rng(0)
    ids = replay.add_frames(rng.integers(0, 255, (4, 60, 80), dtype=np.uint8))
    state, previous = ids, None
    for start in range(0, transitions, 4096):
        n = min(4096, transitions - start)
        new = replay.add_frames(rng.integers(0, 255, (n, 60, 80), dtype=np.uint8))
        for i in range(n):
            nxt = np.concatenate([state[1:], new[i:i + 1]])
            here = replay.add(state, int(rng.integers(8)), float(rng.standard_normal()), False, False, nxt,
                              (1, start + i))
            if previous is not None:
                replay.link(previous, here)
            state, previous = nxt, here
    return trainer


def dqn_rate(trainer: DQNTrainer, seconds: float) -> tuple[float, float]:
    """(updates per second, MB host -> device per update) over `seconds` after a warm-up."""
    at, device = Progress(10**9, 10**9, 0), trainer.algo.device
    for _ in range(5):
        trainer.train(at)
    sync(device)
    moved0, n, t0 = trainer.algo.to_device.bytes, 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(10):
            trainer.train(at)
        n += 10
        sync(device)
    elapsed = time.perf_counter() - t0
    return n / elapsed, (trainer.algo.to_device.bytes - moved0) / n / 2**20


def a3c_rate(device: str, rollouts: int, amp: bool, seconds: float, steps: int = 16) -> tuple[float, float]:
    """(decisions learned per second, MB host -> device per update) for batches of `rollouts`
    rollouts of `steps` steps each."""
    resolved = resolve(device)
    a3c = A3C(A3CConfig(lstm_size=128, optimizer="adam", lr=3e-4, correction="vtrace", normalize_input=True,
                        batch_rollouts=rollouts), NET, budget=10**9, device=resolved, amp=amp)
    rng, z = np.random.default_rng(0), np.zeros((1, 128), np.float32)
    batch = [Rollout(f"a{i}", rng.integers(0, 255, (steps + 1, 4, 60, 80), dtype=np.uint8), rng.integers(0, 8, steps),
                     rng.standard_normal(steps).astype(np.float32), np.full(steps, -2.1, np.float32), z, z, False,
                     False, 0) for i in range(rollouts)]
    for _ in range(3):
        a3c.step(batch, 0)
    sync(resolved.device)
    moved0, n, t0 = a3c.to_device.bytes, 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        a3c.step(batch, 0)
        n += 1
        if n % 10 == 0:
            sync(resolved.device)
    sync(resolved.device)
    elapsed = time.perf_counter() - t0
    return n * rollouts * steps / elapsed, (a3c.to_device.bytes - moved0) / n / 2**20


def devices_found() -> list:
    found = ["cpu"]
    if torch.cuda.is_available():
        found += [f"cuda:{i}" for i in range(torch.cuda.device_count())]
    return found


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--devices", nargs="+", default=None, help="devices to time (default: the CPU and every CUDA device)")
    ap.add_argument("--seconds", type=float, default=3.0, help="seconds a cell (default 3)")
    ap.add_argument("--batches", type=int, nargs="+", default=[32, 256, 512], help="DQN batch sizes")
    ap.add_argument("--rollouts", type=int, nargs="+", default=[8, 32, 64], help="A3C rollouts of 16 per update")
    ap.add_argument("--transitions", type=int, default=50_000, help="transitions in the DQN replay (default 5*10^4)")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (default: the cores)")
    ap.add_argument("--amp", action="store_true", help="--run.amp on CUDA devices (bfloat16 autocast, TF32)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads or os.cpu_count() or 1)
    rows, best = [], {}
    for device in args.devices or devices_found():
        resolved = resolve(device, "--devices")
        enable_fast_math(resolved, args.amp)
        where = ["host"] + (["learner"] if resolved.cuda else [])
        for replay_device in where:
            for batch in args.batches:
                trainer = filled_trainer(device, batch, replay_device, args.amp, args.transitions)
                rate, mb = dqn_rate(trainer, args.seconds)
                rows.append({"device": device, "algo": "dqn", "replay": replay_device, "batch": batch,
                             "updates/s": rate, "decisions learned/s": rate * batch, "MB to device/update": mb,
                             "prefetch": trainer.batches.ahead})
                best[(device, "dqn", batch)] = max(best.get((device, "dqn", batch), 0.0), rate)
                del trainer
                print(f"  {device} dqn replay={replay_device} batch {batch}: {rate:,.1f} updates/s", file=sys.stderr)
        for n in args.rollouts:
            rate, mb = a3c_rate(device, n, args.amp, args.seconds)
            rows.append({"device": device, "algo": "a3c", "replay": "", "batch": f"{n}x16", "updates/s": rate / (n * 16),
                         "decisions learned/s": rate, "MB to device/update": mb, "prefetch": False})
            best[(device, "a3c", n)] = rate
            print(f"  {device} a3c {n} rollouts of 16: {rate:,.0f} decisions learned/s", file=sys.stderr)
    ratios = {}
    for (device, algo, size), rate in best.items():
        base = best.get(("cpu", algo, size))
        if device != "cpu" and base:
            ratios[f"{algo} {size}: {device} / cpu"] = rate / base
    report("learner updates by device" + (" (--amp)" if args.amp else ""), rows, ratios)
    return 0


if __name__ == "__main__":
    sys.exit(main())
