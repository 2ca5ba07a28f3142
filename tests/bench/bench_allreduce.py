"""What a learner group costs (learner/algos/group.py): measured here, then modelled for links.

    python tests/bench/bench_allreduce.py [--reps 100] [--updates 40] [--latency-us 25]

Measured, for each preset's network (DQN: dueling, batch 32 of 4x60x80 stacks, Adam; A3C: 8
rollouts of 16 steps, the LSTM of its preset):
- its gradient, in bytes (float32 parameters, plus the weight the group sums beside them);
- one update of a single learner (forward, backward, step), on this machine's cores;
- one all-reduce of that gradient between K = 2 ranks, processes of their own, gloo on loopback
  (the median of --reps, after a warm-up), and of 8 bytes (the latency of a round here).

Modelled: a ring all-reduce of S bytes over K ranks linked at B bit/s moves 2(K-1)/K * S bytes
per rank in 2(K-1) steps of latency a: t(K) = 2(K-1)/K * 8S/B + 2(K-1) * a (a: --latency-us,
an assumption for TCP between hosts, not a figure measured here). Synchronous ranks wait for it
at every update (gloo does not overlap it with the backward pass here), so an update of the
group takes t_update + t(K), and the group learns K * D / (t_update + t(K)) decisions a second,
D the decisions an update learns (DQN at the presets' replay ratio 0.25: 4; A3C: 128). The
bound: the K from which t(K) is over t_update, when the group spends more time reducing than
computing.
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
from bench_update import NET, a3c_update, dqn_update, timed  # noqa: E402
from harness import report, run_ranks  # noqa: E402


LINKS_GBIT = (1, 10, 100)
KS = (2, 4, 8, 16, 32, 64, 128)
# (name, algorithm, actions, LSTM units, decisions an update learns)
NETWORKS = (("basic DQN", "dqn", 3, 0, 4), ("deathmatch DQN", "dqn", 7, 0, 4),
            ("basic A3C", "a3c", 3, 128, 128), ("deathmatch A3C", "a3c", 7, 256, 128))


def learner_and_step(algo: str, actions: int, lstm: int):
    """(the network, one update's step) of a preset's shapes (bench_update.py's updates)."""
    net = {**NET, "n_actions": actions}
    step = dqn_update(False, net) if algo == "dqn" else a3c_update(False, [16] * 8, net=net, lstm=lstm)
    return step.model, step


def _rank(rank: int, size: int, rendezvous: str, numels: list, reps: int, out) -> None:
    """One rank: all-reduce a buffer of each size reps times; rank 0 reports the medians (ms)."""
    import torch.distributed as dist

    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"file://{rendezvous}", rank=rank, world_size=size)
    medians = []
    for numel in numels:
        buf = torch.ones(numel)
        for _ in range(5):
            dist.all_reduce(buf)
        times = []
        for _ in range(reps):
            dist.barrier()
            t0 = time.perf_counter()
            dist.all_reduce(buf)
            times.append(time.perf_counter() - t0)
        medians.append(float(np.median(times)) * 1e3)
    if rank == 0:
        out.put(medians)
    dist.destroy_process_group()


def allreduce_ms(numels: list, reps: int, size: int = 2) -> list:
    return run_ranks(_rank, size, (numels, reps), 600)


def ring_ms(nbytes: float, k: int, gbit: float, latency_us: float) -> float:
    return (2 * (k - 1) / k * nbytes * 8 / (gbit * 1e9) + 2 * (k - 1) * latency_us * 1e-6) * 1e3


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reps", type=int, default=100, help="all-reduces timed per size (default 100)")
    ap.add_argument("--updates", type=int, default=40, help="updates timed per network (default 40)")
    ap.add_argument("--threads", type=int, default=2, help="torch threads of the timed update (default 2)")
    ap.add_argument("--latency-us", type=float, default=25.0,
                    help="the model's latency of one ring step between hosts, microseconds (default 25: an assumption)")
    ap.add_argument("--update-ms", type=float, default=None,
                    help="model an update of this many ms instead of the one measured (e.g. a GPU's)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    measured = []
    for name, algo, actions, lstm, decisions in NETWORKS:
        model, step = learner_and_step(algo, actions, lstm)
        numel = sum(p.numel() for p in model.parameters()) + 1
        measured.append({"network": name, "gradient_mb": numel * 4 / 2**20, "numel": numel,
                         "update_ms": timed(step, args.updates if algo == "dqn" else max(1, args.updates // 4)),
                         "decisions_per_update": decisions})
    reduce_ms = allreduce_ms([2] + [m["numel"] for m in measured], args.reps)
    latency_ms = reduce_ms[0]
    for m, t in zip(measured, reduce_ms[1:]):
        m["allreduce_ms_k2_loopback"] = t
        m["allreduce / update"] = t / m["update_ms"]
    report("a learner group's all-reduce beside one update, K = 2, gloo on loopback", measured,
           {"all-reduce of 8 bytes, ms (a round's latency here)": latency_ms})
    rows = []
    for m in measured:
        if args.update_ms is not None:
            m["update_ms"] = args.update_ms
        nbytes = m["numel"] * 4
        for gbit in LINKS_GBIT:
            ts = {k: ring_ms(nbytes, k, gbit, args.latency_us) for k in KS}
            bound = next((k for k in KS if ts[k] > m["update_ms"]), None)
            speedup = {k: k * m["update_ms"] / (m["update_ms"] + ts[k]) for k in (2, 8, 32, 128)}
            rows.append({"network": m["network"], "link_gbit": gbit, "t_k2_ms": ts[2], "t_k32_ms": ts[32],
                         "bound_from_k": bound if bound is not None else f">{KS[-1]}",
                         **{f"x{k}": v for k, v in speedup.items()},
                         "decisions_s_k32": 32 * m["decisions_per_update"] / ((m["update_ms"] + ts[32]) / 1e3)})
    update = "measured here" if args.update_ms is None else f"{args.update_ms:g} ms (--update-ms)"
    report(f"the model: ring all-reduce at {args.latency_us:g} us a step, updates {update}; "
           "xK = the group's speed over one learner's", rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
