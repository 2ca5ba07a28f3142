"""One rank of a learner group for tests/learner/algos/test_group.py, as a process of its own:

    python tests/learner/algos/group_ranks.py ALGO RANK SIZE RENDEZVOUS OUT

It joins the group (gloo on loopback), takes the rounds of `plan(ALGO)` with its share of each
round's batch (none: an idle step), and writes its parameters, buffers and counters to OUT (.npz).
The test runs the same rounds on a single learner over each round's union, in its own process.
"""
import os
import sys

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
TESTS = os.path.dirname(os.path.dirname(HERE))  # tests/ (this is tests/learner/algos/)
if __name__ == "__main__":  # run as a script: the project first, before tests/'s folders of the same names
    sys.path[0:1] = [os.path.dirname(TESTS)]
    sys.path += [HERE, TESTS]

from common.config import Config  # noqa: E402
from learner.algos.a3c.config import A3CConfig  # noqa: E402
from learner.algos.a3c.trainer import A3C  # noqa: E402
from learner.algos.dqn.trainer import DQN  # noqa: E402
from learner.algos.group import Group  # noqa: E402

NET = {"arch": "mnih2013", "history": 6, "height": 60, "width": 80, "n_actions": 3}
# each round: how many transitions (DQN) or rollouts (A3C) each rank holds; 0: an idle step
# (both idle: no rank had a batch, and nobody steps)
SHARES = [(3, 5), (4, 4), (6, 0), (0, 0), (0, 2), (2, 3)]
ROUNDS = sum(1 for s in SHARES if sum(s))  # the updates taken


def dqn() -> Config:
    cfg = Config()
    cfg.dqn.optimizer, cfg.dqn.lr, cfg.dqn.double, cfg.dqn.dueling = "adam", 1e-3, True, True
    cfg.dqn.loss, cfg.dqn.normalize_input, cfg.dqn.target_update_period = "huber", True, 2
    return cfg


def a3c() -> A3CConfig:
    return A3CConfig(lstm_size=32, lr=1e-3, optimizer="adam", correction="vtrace", normalize_advantages=True,
                     normalize_input=True)


def build(algo: str, group=None):
    if algo == "dqn":
        return DQN(dqn(), NET, group=group)
    return A3C(a3c(), NET, budget=10**6, seed=1, group=group)


def dqn_round(k: int) -> dict:
    """Round k's union batch of transitions (numpy), the same in every process."""
    rng = np.random.default_rng(100 + k)
    n = sum(SHARES[k])
    return {"states": rng.integers(0, 255, (n, 6, 60, 80), dtype=np.uint8),
            "next_states": rng.integers(0, 255, (n, 6, 60, 80), dtype=np.uint8),
            "actions": rng.integers(0, 3, n), "rewards": rng.standard_normal(n).astype(np.float32),
            "terminals": rng.random(n) < 0.2}


def a3c_round(k: int) -> list:
    """Round k's union of rollouts, of different lengths, some ending in a terminal."""
    from feeding import RECURRENT, Fed
    from learner.algos.a3c.rollouts import RolloutAssembler
    from rollouts import learner_spec, random_rollouts

    rng = np.random.default_rng(200 + k)
    n = sum(SHARES[k])
    shapes = [(int(rng.integers(2, 7)), bool(rng.random() < 0.3)) for _ in range(n)]
    return random_rollouts(Fed(RolloutAssembler(learner_spec()), learner_spec(), RECURRENT), rng, shapes)


def share(union, k: int, rank: int):
    """This rank's part of round k's union (None: none)."""
    start = sum(SHARES[k][:rank])
    n = SHARES[k][rank]
    if n == 0:
        return None
    if isinstance(union, dict):
        return {key: a[start:start + n] for key, a in union.items()}
    return union[start:start + n]


def take_round(learner, batch) -> None:
    if batch is None:
        learner.idle_step(observations=0)
    else:
        learner.update(batch, observations=0)


def state_of(learner, algo: str) -> dict:
    model = learner.online if algo == "dqn" else learner.model
    out = {f"p/{k}": v.detach().cpu().numpy().copy() for k, v in model.state_dict().items()}
    if algo == "dqn":
        out.update({f"t/{k}": v.detach().cpu().numpy().copy() for k, v in learner.target.state_dict().items()})
    out.update({f"g/{k}": p.grad.detach().cpu().numpy().copy() for k, p in model.named_parameters()
                if p.grad is not None})  # the last update's gradient, reduced and clipped
    out["updates"] = np.array(learner.updates)
    return out


def main(algo: str, rank: int, size: int, rendezvous: str, out: str) -> None:
    torch.set_num_threads(1)
    group = Group.join(f"file://{rendezvous}", rank, size, timeout_s=60)
    try:
        learner = build(algo, group)
        for k in range(len(SHARES)):
            union = dqn_round(k) if algo == "dqn" else a3c_round(k)
            take_round(learner, share(union, k, rank))
        np.savez(out, collectives=np.array(group.collectives), **state_of(learner, algo))
    finally:
        Group.leave()


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4], sys.argv[5])
