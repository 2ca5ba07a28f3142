"""One learner update, timed in one process with and without the input statistics
(`normalize_input`), alternating, so the cost of the normalization is a ratio measured side by
side. The shapes are the basic preset's: DQN dueling double, batch 32 of 4x60x80 stacks, Adam;
A3C 8 rollouts of 16 steps, LSTM 128. `--lengths` gives the A3C rollouts' steps instead: on
`basic` a learned policy's episodes are short, so most rollouts end early, in a terminal.

    python tests/bench/bench_update.py --updates 200 --rounds 3
    python tests/bench/bench_update.py --lengths 16 5 9 16 3 7 12 4   # a batch as basic's learner sees them
    python tests/bench/bench_update.py --heap default   # glibc's malloc thresholds, not the learner's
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
from common.heap import keep_freed_memory  # noqa: E402
from learner.algos.a3c.trainer import A3C  # noqa: E402
from learner.algos.dqn.trainer import DQN  # noqa: E402
from learner.algos.a3c.rollouts import Rollout  # noqa: E402

NET = {"arch": "mnih2013", "history": 4, "height": 60, "width": 80, "n_actions": 3}


def dqn_update(normalize: bool, net: dict = NET):
    """One update's step (a function), its network as `step.model`, its DQN as `step.algo`."""
    cfg = Config()
    cfg.dqn.batch_size, cfg.dqn.optimizer, cfg.dqn.double, cfg.dqn.dueling = 32, "adam", True, True
    cfg.dqn.loss, cfg.dqn.normalize_input, cfg.dqn.target_update_period = "huber", normalize, 250
    dqn, rng, n = DQN(cfg, net), np.random.default_rng(0), net["n_actions"]
    batch = {"states": rng.integers(0, 255, (32, 4, 60, 80), dtype=np.uint8),
             "next_states": rng.integers(0, 255, (32, 4, 60, 80), dtype=np.uint8),
             "actions": rng.integers(0, n, 32), "rewards": rng.standard_normal(32).astype(np.float32),
             "terminals": rng.random(32) < 0.1}

    def step():
        return dqn.update(batch, 0)

    step.model, step.algo = dqn.online, dqn
    return step


def a3c_update(normalize: bool, lengths: list, full: int = 16, net: dict = NET, lstm: int = 128):
    """An update over rollouts of `lengths` steps: a full one bootstraps from the state after
    it, a shorter one ended in a terminal (no state after it). Its network as `step.model`, its
    A3C as `step.algo`."""
    a3c = A3C(A3CConfig(lstm_size=lstm, optimizer="adam", lr=3e-4, correction="vtrace", normalize_input=normalize),
              net, budget=10**9)
    rng, z = np.random.default_rng(0), np.zeros((1, lstm), np.float32)
    rollouts = [Rollout(f"a{i}", rng.integers(0, 255, (t + int(t >= full), 4, 60, 80), dtype=np.uint8),
                        rng.integers(0, net["n_actions"], t), rng.standard_normal(t).astype(np.float32),
                        np.full(t, -1.1, np.float32), z, z, t < full, False, 0) for i, t in enumerate(lengths)]

    def step():
        return a3c.update(rollouts, 0)

    step.model, step.algo = a3c.model, a3c
    return step


def timed(step, n: int) -> float:
    for _ in range(5):  # warm-up
        step()
    t0 = time.perf_counter()
    for _ in range(n):
        step()
    return (time.perf_counter() - t0) / n * 1e3


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--updates", type=int, default=200, help="updates per timing (default 200)")
    ap.add_argument("--rounds", type=int, default=3, help="alternating rounds (default 3)")
    ap.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    ap.add_argument("--lengths", type=int, nargs="+", default=[16] * 8, metavar="T",
                    help="steps of each A3C rollout of the batch, at most 16 (default: 8 of 16)")
    ap.add_argument("--heap", choices=["kept", "default"], default="kept",
                    help="kept: the learner's malloc thresholds (--run.keep_heap, the default); default: the C library's")
    args = ap.parse_args()
    if args.heap == "kept" and not keep_freed_memory():
        print("this C library has no glibc mallopt: its own allocator is timed", file=sys.stderr)
    if not all(1 <= t <= 16 for t in args.lengths):
        ap.error("--lengths: each rollout has 1 to 16 steps (the preset's rollout_steps)")
    torch.set_num_threads(args.threads)
    steps = {(algo, norm): make(norm) for algo, make in
             (("dqn", dqn_update), ("a3c", lambda norm: a3c_update(norm, args.lengths))) for norm in (False, True)}
    ms = {k: [] for k in steps}
    for _ in range(args.rounds):
        for k, step in steps.items():
            ms[k].append(timed(step, args.updates if k[0] == "dqn" else max(args.updates // 4, 1)))
    rows = [{"algo": algo, "normalize_input": norm, "ms_per_update": float(np.median(ms[(algo, norm)])),
             "rounds": " ".join(f"{m:.1f}" for m in ms[(algo, norm)])} for algo, norm in steps]
    ratios = {f"{algo}: with / without": float(np.median(ms[(algo, True)]) / np.median(ms[(algo, False)]))
              for algo in ("dqn", "a3c")}
    report(f"one learner update, with and without normalize_input (heap {args.heap})", rows, ratios)
    return 0


if __name__ == "__main__":
    sys.exit(main())
