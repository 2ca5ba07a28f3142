"""Adding an algorithm takes its folder's code, one registry entry and its config section, and
nothing else: a tiny feed-forward policy-gradient learner, written and registered here in the
test file, learns from a real actor process that is told by the welcome which arrays to send
(behaviour log-probabilities of an epsilon-greedy head, which no built-in DQN run asks for)."""
from __future__ import annotations

import math
import os
import subprocess
import sys
import threading
from dataclasses import dataclass

import numpy as np
import pytest
import torch
from conftest import wait_until

from common.config import Config, Section, opt
from common.networks import build_network
from common.scenario import button_names, obs_spec
from learner.algos import optim, registry
from learner.algos.base import Algorithm, Ingested, Progress, trunk
from learner.cli import compose
from learner.gate import Chunk

pytestmark = pytest.mark.slow
ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
EPSILON = 0.5


# -- the algorithm: what a contributor writes in learner/algos/tinypg/ ---------------------------
@dataclass
class TinyPGConfig(Section):
    """A feed-forward policy gradient on a Q head's outputs as logits (a test's algorithm)."""

    lr: float = opt(1e-3, "learning rate", min=0.0)
    gamma: float = opt(0.9, "discount factor", min=0.0, max=1.0)


class TinyPG:
    """REINFORCE with a mean baseline, importance-weighted by pi/mu from each chunk's
    behaviour_logp; the stacks are rebuilt from the frames and the stream's tail."""

    def __init__(self, cfg: Config, net: dict, spec):
        self.c, self.spec = cfg.tinypg, spec
        self.model = build_network(net)
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=self.c.lr)
        self.updates, self.pending, self.logps = 0, [], []

    def epsilon(self, at: Progress) -> float:  # the Explores role: actors explore at this rate
        return EPSILON

    def ingest(self, chunk: Chunk, at: Progress) -> Ingested:
        m, a, h, k = chunk.meta, chunk.arrays, self.spec.history, self.spec.frames_per_step
        tail, frames = (a["frames"][:h], a["frames"][h:]) if chunk.tail is None else (chunk.tail, a["frames"])
        states = [tail]
        for i in range(m["n_steps"] - 1):
            tail = np.concatenate([tail, frames[i * k:(i + 1) * k]])[-h:]
            states.append(tail)
        if not m["terminal"]:
            tail = np.concatenate([tail, frames[-k:]])[-h:]
        self.pending.append((np.stack(states), a["actions"].astype(np.int64), a["rewards"].copy(),
                             a["behaviour_logp"].copy()))
        self.logps.extend(a["behaviour_logp"].tolist())
        return Ingested(m["n_steps"], tail)

    def train(self, at: Progress) -> bool:
        if not self.pending:
            return False
        states, actions, rewards, mu = self.pending.pop(0)
        returns = np.zeros(len(rewards), np.float32)
        acc = 0.0
        for t in range(len(rewards) - 1, -1, -1):
            acc = rewards[t] + self.c.gamma * acc
            returns[t] = acc
        logp = torch.log_softmax(self.model(torch.from_numpy(states)), -1)
        chosen = logp.gather(1, torch.from_numpy(actions)[:, None])[:, 0]
        weight = torch.exp(chosen.detach() - torch.from_numpy(mu)).clamp(max=1.0)
        advantage = torch.from_numpy(returns - returns.mean())
        optim.step(self.optimizer, -(weight * advantage * chosen).sum(), self.c.lr, 0.0)
        self.updates += 1
        return True

    def metrics(self) -> dict:
        return {}

    def state_dict(self) -> dict:
        return {"model": self.model.state_dict(), "updates": self.updates}

    def load_state_dict(self, state: dict) -> None:
        self.model.load_state_dict(state["model"])
        self.updates = state["updates"]


# -- its registry entry -------------------------------------------------------------------------
TINYPG = Algorithm("tinypg", lambda cfg, spec: ({**trunk(cfg, spec), "head": "q"}, spec), TinyPG, "model",
                   epoch_observations=10**6, eval_observations=100, steps_per_message=lambda cfg: 8,
                   arrays=("behaviour_logp",), config=("tinypg", TinyPGConfig))


@pytest.fixture
def tinypg():
    registry.register(TINYPG)
    yield TINYPG
    registry.unregister(TINYPG.name)


def test_a_registered_algorithm_learns_from_a_real_actor(tinypg, tmp_path, base_port):
    cfg = Config.from_dict({"env": {"scenario": "basic", "max_episode_frames": 0, "frame_skip": 4},
                            "run": {"algo": "tinypg", "total_observations": 10**9, "evaluate": False,
                                    "progress_interval_s": 0.5, "run_root": str(tmp_path)},
                            "tinypg": {"lr": 3e-3}, "service": {"port": base_port}})
    assert cfg.tinypg.lr == 3e-3 and cfg.to_dict()["tinypg"] == {"lr": 3e-3, "gamma": 0.9}
    run_dir = tmp_path / "run"
    (run_dir / "checkpoints").mkdir(parents=True)
    learner = compose(cfg, str(run_dir), obs_spec(cfg.env), button_names(cfg.env))
    thread = threading.Thread(target=learner.run, daemon=True)
    thread.start()
    log = open(tmp_path / "actor.log", "w")
    actor = subprocess.Popen([sys.executable, "-m", "actor", "--learner", f"tcp://127.0.0.1:{base_port}",
                              "--workers", "1"], cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
    try:
        wait_until(lambda: learner.trainer.updates >= 20 and learner.c.episodes >= 1, 120,
                   "20 updates of the registered algorithm from the actor's chunks")
    finally:
        actor.terminate()
        actor.wait(30)
        learner.stopping = True
        thread.join(30)
    assert "1 game" in open(tmp_path / "actor.log").read()  # it joined the run
    assert learner.rejected.total == 0, learner.rejected.counts
    # the actor sent what the welcome listed: behaviour_logp of its epsilon-greedy head, as
    # PROTOCOL.md says (-log 3 while it had no weights, then eps/A + (1 - eps) for the greedy action or eps/A)
    n = 3
    allowed = [-math.log(n), math.log(EPSILON / n + 1 - EPSILON), math.log(EPSILON / n)]
    seen = np.asarray(learner.trainer.logps)
    assert np.isclose(seen[:, None], allowed, atol=1e-6).any(axis=1).all()
    assert np.isclose(seen, allowed[1], atol=1e-6).any() and np.isclose(seen, allowed[2], atol=1e-6).any()
