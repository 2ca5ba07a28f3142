"""A learner group's learning speed at K ranks (learner/algos/group.py): K processes, each with
its share of the host's cores, take updates together (each its own batch, one all-reduce of the
gradient per update, gloo on loopback), as `--group.learners K` does on one host. Printed for
each K: the group's updates per second, what they learn per second (DQN: transitions sampled;
A3C: agent steps of the rollouts), and the speed over K = 1 measured in the same run. The
shapes are bench_update.py's (basic's preset: DQN batch 32, A3C 8 rollouts of 16, LSTM 128).

    python tests/bench/bench_group.py --ranks 1 2 --algos dqn a3c --seconds 10
    python tests/bench/bench_group.py --ranks 1 2 4 --threads 4      # a 16-core host: 4 threads a rank

Each rank has --threads torch threads (default: the cores this process may use, divided by K).
On a host with fewer cores than K x threads the ranks share them, and the figure says so.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import torch

sys.path.insert(0, os.path.dirname(__file__))
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))
from bench_update import NET, a3c_update, dqn_update  # noqa: E402
from harness import report, run_ranks  # noqa: E402

from common.cores import available_cores  # noqa: E402

LEARNS = {"dqn": 32, "a3c": 8 * 16}  # what one rank's update learns: a batch of 32; 8 rollouts of 16 steps


def _rank(rank: int, size: int, rendezvous: str, algo: str, threads: int, seconds: float, out) -> None:
    """One rank: warm up, then take group updates for about `seconds` (rank 0 decides how many,
    so every rank takes as many); rank 0 reports updates per second."""
    from learner.algos.group import Group

    torch.set_num_threads(threads)
    step = dqn_update(False) if algo == "dqn" else a3c_update(False, [16] * 8)
    group = Group.join(f"file://{rendezvous}", rank, size) if size > 1 else None
    step.algo.group = group
    for _ in range(3):
        step()
    t0 = time.perf_counter()
    n = 0
    while True:  # rank 0's clock decides: one float a round, on every rank
        step()
        n += 1
        more = torch.tensor([float(time.perf_counter() - t0 < seconds)]) if rank == 0 else torch.zeros(1)
        if group is not None:
            group.sum_(more)
        if not more.item():
            break
    elapsed = time.perf_counter() - t0
    if rank == 0:
        out.put({"updates": n, "elapsed_s": elapsed, "wait_s": group.wait_s if group else 0.0})
    if group is not None:
        Group.leave()


def group_speed(algo: str, size: int, threads: int, seconds: float) -> dict:
    got = run_ranks(_rank, size, (algo, threads, seconds), seconds * 10 + 300)
    per_s = got["updates"] / got["elapsed_s"]
    return {"algo": algo, "ranks": size, "threads_per_rank": threads, "updates": got["updates"],
            "updates_per_s": per_s, "learned_per_s": per_s * LEARNS[algo] * size,
            "collective_wait_share": got["wait_s"] / got["elapsed_s"]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2], help="group sizes K to time (default 1 2)")
    ap.add_argument("--algos", nargs="+", default=["dqn", "a3c"], choices=sorted(LEARNS))
    ap.add_argument("--seconds", type=float, default=10.0, help="seconds of updates timed per K (default 10)")
    ap.add_argument("--threads", type=int, default=0, help="torch threads per rank; 0 = the cores here / K (default)")
    args = ap.parse_args()
    cores = available_cores()
    rows = []
    for algo in args.algos:
        for k in args.ranks:
            threads = args.threads or max(1, cores // k)
            row = group_speed(algo, k, threads, args.seconds)
            row["cores_shared"] = k * threads > cores
            rows.append(row)
        one = next((r["learned_per_s"] for r in rows if r["algo"] == algo and r["ranks"] == 1), None)
        for r in rows:
            if r["algo"] == algo:
                r["x_over_k1"] = r["learned_per_s"] / one if one else None
    report(f"a learner group's learning speed, gloo on loopback, {cores} cores here "
           f"(NET {NET['height']}x{NET['width']}x{NET['history']})", rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
