"""Central batched inference (SEED-style) against each actor's own forward pass, on one host.

The issue asks for central inference only if it wins here, measured first. This bench plays the
preset's game in N processes for the same wall time, in three ways, alternating round by round:

- `game`:    random actions, no network: the ceiling any way of inferring can approach;
- `local`:   each process steps its own network, one stack at a time (what doomfleet's actors do);
- `central`: the N processes only play; one more process holds the network and answers their
             stacks over ZeroMQ (ipc), batching the stacks that are waiting, with each game's
             recurrent state kept beside the network, as SEED RL does.

Every forward pass is made (DQN greedy, A3C sampling), so `local` pays its full inference cost.
It prints decisions/s of each way, the central server's mean batch, and central / local.

    python tests/bench/bench_central_inference.py --config configs/basic.toml --algo a3c --seconds 30
"""
from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import sys
import tempfile
import time

import numpy as np
import torch
import zmq

sys.path.insert(0, os.path.dirname(__file__))
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))
from a2c_probe import settings  # noqa: E402
from harness import report  # noqa: E402

from actor.env import DoomEnv  # noqa: E402
from common.acting import acting_for  # noqa: E402
from common.scenario import obs_spec  # noqa: E402
from learner.algos.registry import ALGORITHMS  # noqa: E402

RESET, STEP, BYE = b"r", b"s", b"b"
WAYS = ("game", "local", "batched", "central")


def description(cfg, algo: str, spec) -> dict:
    """The network description a run of `algo` would send its actors."""
    return ALGORITHMS[algo].network(cfg, spec)[0]


def play(env: DoomEnv, seconds: float, choose) -> int:
    """Decisions made in `seconds` of one game; choose(stack, new_episode) -> action."""
    stack, new, n = env.reset(), True, 0
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        r = env.step(choose(stack, new))
        n += 1
        new = r.terminal or r.truncated
        stack = env.reset() if new else env.stack
    env.close()
    return n


def game_worker(args, seed: int, out) -> None:
    cfg = settings(args.config, args.set)
    rng, env = np.random.default_rng(seed), DoomEnv(cfg.env, seed=seed)
    out.put(("game", play(env, args.seconds, lambda stack, new: int(rng.integers(env.spec.n_actions)))))


def local_worker(args, seed: int, out) -> None:
    torch.set_num_threads(1)
    cfg = settings(args.config, args.set)
    env = DoomEnv(cfg.env, seed=seed)
    acting = acting_for(description(cfg, args.algo, env.spec), seed)
    state = [None]

    def choose(stack, new):
        if new:
            state[0] = acting.initial_state(1)
        step = acting.step(stack[None], state[0], epsilon=0.0, outputs=False)
        state[0] = step.state
        return int(step.actions[0])

    out.put(("local", play(env, args.seconds, choose)))


def batched_worker(args, seed: int, out) -> None:
    """`--games` games in this process, their stacks stepped through one forward pass (what a
    doomfleet actor with `--run.games_per_actor` does)."""
    torch.set_num_threads(1)
    cfg = settings(args.config, args.set)
    envs = [DoomEnv(cfg.env, seed=seed + 1_000_000 * j) for j in range(args.games)]
    acting = acting_for(description(cfg, args.algo, envs[0].spec), seed)
    stacks = np.stack([env.reset() for env in envs])
    state, n = acting.initial_state(args.games), 0
    end = time.monotonic() + args.seconds
    while time.monotonic() < end:
        step = acting.step(stacks, state, epsilon=0.0, outputs=False)
        state = step.state
        for j, env in enumerate(envs):
            r = env.step(int(step.actions[j]))
            n += 1
            if r.terminal or r.truncated:
                stacks[j] = env.reset()
                if state is not None:
                    with torch.inference_mode():  # the state is an inference tensor
                        for s in state:
                            s[j] = 0
            else:
                stacks[j] = env.stack
    for env in envs:
        env.close()
    out.put(("batched", n))


def central_client(args, seed: int, address: str, out) -> None:
    env = DoomEnv(settings(args.config, args.set).env, seed=seed)
    sock = zmq.Context.instance().socket(zmq.DEALER)
    sock.connect(address)

    def choose(stack, new):
        sock.send_multipart([RESET if new else STEP, stack])
        return sock.recv()[0]

    n = play(env, args.seconds, choose)
    sock.send_multipart([BYE, b""])
    sock.close(linger=1000)
    out.put(("central", n))


def central_server(args, address: str, ready, out) -> None:
    torch.set_num_threads(args.server_threads)
    cfg = settings(args.config, args.set)
    spec = obs_spec(cfg.env)
    acting = acting_for(description(cfg, args.algo, spec), 0)
    sock = zmq.Context.instance().socket(zmq.ROUTER)
    sock.bind(address)
    ready.set()
    states: dict = {}  # client identity -> its game's recurrent state
    live, batches, served = args.actors, 0, 0
    poller = zmq.Poller()
    poller.register(sock, zmq.POLLIN)
    while live:
        waiting = [sock.recv_multipart()]
        deadline = time.monotonic() + args.max_wait_ms / 1000.0
        while len(waiting) < live:  # the rest of a full batch, for at most max_wait_ms
            left = deadline - time.monotonic()
            if not poller.poll(max(left, 0.0) * 1000.0):
                break
            waiting.append(sock.recv_multipart())
        batch = []
        for ident, kind, stack in waiting:
            if kind == BYE:
                live -= 1
                continue
            if kind == RESET or ident not in states:
                states[ident] = acting.initial_state(1)
            batch.append((ident, np.frombuffer(stack, np.uint8).reshape(spec.history, spec.height, spec.width)))
        if not batch:
            continue
        stacks = np.stack([s for _, s in batch])
        if acting.recurrent:
            h = torch.cat([states[i][0] for i, _ in batch])
            c = torch.cat([states[i][1] for i, _ in batch])
            step = acting.step(stacks, (h, c), outputs=False)
            for k, (ident, _) in enumerate(batch):
                states[ident] = (step.state[0][k:k + 1], step.state[1][k:k + 1])
        else:
            step = acting.step(stacks, epsilon=0.0, outputs=False)
        for (ident, _), action in zip(batch, step.actions):
            sock.send_multipart([ident, bytes([int(action)])])
        batches += 1
        served += len(batch)
    sock.close(linger=0)
    out.put(("batch", served / max(batches, 1)))


def run_round(args, way: str) -> dict:
    ctx = mp.get_context("spawn")
    out = ctx.Queue()
    mean_batch = None
    seeds = [1000 * (i + 1) for i in range(args.actors)]
    if way == "central":
        address = f"ipc://{tempfile.mkdtemp(prefix='seed-')}/inference"
        ready = ctx.Event()
        server = ctx.Process(target=central_server, args=(args, address, ready, out))
        server.start()
        if not ready.wait(60):
            raise RuntimeError("the central server did not start")
        procs = [server] + [ctx.Process(target=central_client, args=(args, s, address, out)) for s in seeds]
    else:
        target = {"game": game_worker, "local": local_worker, "batched": batched_worker}[way]
        procs = [ctx.Process(target=target, args=(args, s, out)) for s in seeds]
    for p in procs:
        if p.pid is None:
            p.start()
    decisions = 0
    for _ in range(len(procs)):
        kind, value = out.get(timeout=args.seconds + 120)
        if kind == "batch":
            mean_batch = value
        else:
            decisions += value
    for p in procs:
        p.join(30)
    return {"way": way, "decisions_per_s": decisions / args.seconds, "mean_batch": mean_batch}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default="configs/basic.toml", help="a preset (default configs/basic.toml)")
    ap.add_argument("--set", nargs="*", default=[], metavar="SECTION.FIELD=VALUE", help="overrides, e.g. env.frame_skip=1")
    ap.add_argument("--algo", choices=["dqn", "a3c"], default="a3c", help="whose network infers (default a3c)")
    ap.add_argument("--actors", type=int, default=2, help="game processes (default 2, one per core here)")
    ap.add_argument("--seconds", type=float, default=30.0, help="wall time of each way in each round (default 30)")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--games", type=int, default=4, help="games per process of the `batched` way (default 4)")
    ap.add_argument("--ways", nargs="+", choices=WAYS, default=list(WAYS), help="the ways to run (default all)")
    ap.add_argument("--server-threads", type=int, default=1, help="torch threads of the central server (default 1)")
    ap.add_argument("--max-wait-ms", type=float, default=2.0,
                    help="how long the server waits to fill a batch with every game's stack (default 2)")
    args = ap.parse_args()
    rows = []
    for r in range(args.rounds):
        for way in args.ways:
            rows.append({"round": r + 1, **run_round(args, way)})
            print(f"round {r + 1} {way}: {rows[-1]['decisions_per_s']:,.0f} decisions/s", file=sys.stderr, flush=True)

    def mean(way):
        return float(np.mean([x["decisions_per_s"] for x in rows if x["way"] == way]))

    ratios = {f"{a} / {b}": mean(a) / mean(b) for a, b in (("central", "local"), ("batched", "local"),
                                                         ("local", "game"), ("central", "game"), ("batched", "game"))
              if a in args.ways and b in args.ways}
    report(f"inference ways, {args.algo}, {args.actors} processes, {args.games} games each in `batched`, "
           f"{os.cpu_count()} cores, {args.config}", rows, ratios)
    return 0


if __name__ == "__main__":
    sys.exit(main())
