"""Adding an algorithm touches no file but its own: a feed-forward policy-gradient learner with a
head of its own (the thesis's trunk, then a softmax over the actions and a value; no LSTM), its
acting rule, its config section and its trainer are all written here, and this file is its
plugin (common/plugins.py), registered as another package's algorithm would be. A real actor
process loads this file as its plugin (DOOMFLEET_PLUGINS), builds the head the welcome names,
samples its softmax and streams to the learner, which learns; the evaluator process of an
epoch builds it too. The actor's behaviour log-probabilities are the head's softmax under the
weights it held: nothing in it was another head's rule."""
from __future__ import annotations

import glob
import json
import os
import subprocess
import sys
import threading
from dataclasses import dataclass

import numpy as np
import pytest
import torch
from torch import nn

from common.acting import Acting, Step, as_input
from common.config import Config, Section, opt, register_section
from common.networks import ConvTrunk, build_network, register_head, unregister_head
from learner.algos import optim, registry
from learner.algos.base import Algorithm, Ingested, Progress, trunk
from learner.gate import LOG_PROBABILITIES, Chunk

pytestmark = pytest.mark.slow
TESTS = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(TESTS)
HEAD = "tinypg_softmax"
PLUGIN = f"{__name__}:plugin"  # what a process loads: this module, then its plugin()


# -- what every process needs: its section, its head and the rule that acts with it ---------------
@dataclass
class TinyPGConfig(Section):
    """A feed-forward policy gradient with a value baseline (a test's algorithm)."""

    lr: float = opt(1e-3, "Adam's learning rate", min=0.0)
    gamma: float = opt(0.9, "discount factor", min=0.0, max=1.0)
    value_coef: float = opt(0.5, "scale of the value's loss", min=0.0)


class SoftmaxPolicy(nn.Module):
    """The thesis's convolutional trunk, then action logits and a state value side by side."""

    recurrent = False

    def __init__(self, arch: str, history: int, height: int, width: int, n_actions: int,
                 normalize_input: bool = False):
        super().__init__()
        self.trunk = ConvTrunk(arch, history, height, width, normalize_input)
        self.logits = nn.Linear(self.trunk.out_dim, n_actions)
        self.value = nn.Linear(self.trunk.out_dim, 1)

    def forward(self, frames: torch.Tensor) -> tuple:
        x = self.trunk(frames)
        return self.logits(x), self.value(x).squeeze(-1)


class SoftmaxSampling(Acting):
    """Sample the softmax (its most probable action where greedy); the chosen actions'
    log-probabilities go to the learner with each chunk."""

    gives = {"behaviour_logp": "logp"}
    sends = ("behaviour_logp",)

    def __init__(self, model: nn.Module, seed: int):
        self.model = model
        self._gen = torch.Generator().manual_seed(seed)

    def step(self, stacks: np.ndarray, state=None, epsilon=0.0, greedy=None, outputs: bool = True,
             logp: bool = True) -> Step:
        with torch.inference_mode():
            logits, values = self.model(as_input(self.model, stacks))
            log_probs = torch.log_softmax(logits.float(), -1).cpu()
            actions = torch.multinomial(log_probs.exp(), 1, generator=self._gen)[:, 0]
            if greedy is not None and np.any(greedy):
                actions = torch.where(torch.from_numpy(np.asarray(greedy, bool)), log_probs.argmax(-1), actions)
            chosen = log_probs.gather(1, actions[:, None])[:, 0]
        out = {"probs": log_probs.exp().numpy(), "value": values.float().cpu().numpy()} if outputs else {}
        return Step(actions.numpy().astype(np.int64), chosen.numpy().astype(np.float32), out)


# -- what only the learner needs: its trainer and its record ---------------------------------
def stacks_of(chunk: Chunk, spec) -> tuple:
    """(the stack of each of the chunk's steps, the stream's tail after it), rebuilt from its
    frames and the tail its stream left."""
    m, a, h, k = chunk.meta, chunk.arrays, spec.history, spec.frames_per_step
    tail, frames = (a["frames"][:h], a["frames"][h:]) if chunk.tail is None else (chunk.tail, a["frames"])
    states = [tail]
    for i in range(m["n_steps"] - 1):
        tail = np.concatenate([tail, frames[i * k:(i + 1) * k]])[-h:]
        states.append(tail)
    if not m["terminal"]:
        tail = np.concatenate([tail, frames[-k:]])[-h:]
    return np.stack(states), tail


class TinyPG:
    """REINFORCE with the learned value as its baseline: one update per chunk, on its stacks.
    It keeps what the actor said it did (`acted`: the weights version, stacks, actions and
    behaviour log-probabilities of each chunk acted with weights it was sent)."""

    def __init__(self, cfg: Config, net: dict, spec, device):
        self.c, self.spec = cfg.tinypg, spec
        torch.manual_seed(cfg.run.seed)
        self.model = build_network(net)
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=self.c.lr)
        self.updates, self.pending, self.acted, self.episodes = 0, [], [], 0

    def ingest(self, chunk: Chunk, at: Progress) -> Ingested:
        states, tail = stacks_of(chunk, self.spec)
        a = chunk.arrays
        self.pending.append((states, a["actions"].astype(np.int64), a["rewards"].astype(np.float32)))
        if chunk.meta["policy_version"] > 0 and len(self.acted) < 200:
            self.acted.append((chunk.meta["policy_version"], states, a["actions"].astype(np.int64),
                               a["behaviour_logp"].copy()))
        self.episodes += chunk.ends
        return Ingested(chunk.n_steps, tail)

    def train(self, at: Progress) -> bool:
        if not self.pending:
            return False
        states, actions, rewards = self.pending.pop(0)
        returns, acc = np.zeros(len(rewards), np.float32), 0.0
        for t in range(len(rewards) - 1, -1, -1):
            acc = rewards[t] + self.c.gamma * acc
            returns[t] = acc
        logits, values = self.model(torch.from_numpy(states))
        chosen = torch.log_softmax(logits, -1).gather(1, torch.from_numpy(actions)[:, None])[:, 0]
        ret = torch.from_numpy(returns)
        loss = -((ret - values.detach()) * chosen).mean() + self.c.value_coef * ((ret - values) ** 2).mean()
        optim.step(self.optimizer, loss, self.c.lr, 0.0)
        self.updates += 1
        return True

    def metrics(self) -> dict:
        return {}

    def state_dict(self) -> dict:
        return {"model": self.model.state_dict(), "updates": self.updates}

    def load_state_dict(self, state: dict) -> None:
        self.model.load_state_dict(state["model"])
        self.updates = state["updates"]


TINYPG = Algorithm("tinypg", lambda cfg, spec: ({**trunk(cfg, spec), "head": HEAD}, spec), TinyPG, "model",
                   epoch_observations=10**6, eval_observations=100, steps_per_message=lambda cfg: 8,
                   arrays={"behaviour_logp": LOG_PROBABILITIES}, config=("tinypg", TinyPGConfig))


# -- the plugin: what each process that loads it runs ---------------------------------------
def plugin() -> None:
    register_section("tinypg", TinyPGConfig)
    register_head(HEAD, SoftmaxPolicy, SoftmaxSampling)
    registry.register(TINYPG)


def unplug() -> None:
    registry.unregister(TINYPG.name)
    unregister_head(HEAD)


class WeightsLog:
    """A hook beside the learner's loop (learner/hooks.py): a copy of each weights version
    broadcast, the newest 60."""

    def __init__(self):
        self.versions: dict = {}

    def bind(self, ctx, host: str, curve=None) -> None:
        pass

    def start(self) -> None:
        pass

    def on_weights(self, version: int, model: nn.Module) -> None:
        self.versions[version] = {k: v.detach().clone() for k, v in model.state_dict().items()}
        while len(self.versions) > 60:
            self.versions.pop(min(self.versions))

    def metrics(self) -> dict:
        return {}

    def stop(self) -> None:
        pass


@pytest.fixture
def plugged(monkeypatch):
    """This process registers the algorithm as loading the plugin does; the processes it starts
    (the actor, the evaluator) are told to load it."""
    monkeypatch.setenv("DOOMFLEET_PLUGINS", PLUGIN)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in (TESTS, os.environ.get("PYTHONPATH")) if p))
    plugin()
    yield
    unplug()


def test_a_feed_forward_learner_with_a_head_of_its_own_learns_from_a_real_actor(plugged, tmp_path, base_port):
    from conftest import wait_until
    from common.scenario import button_names, obs_spec
    from learner.service import Learner

    cfg = Config.from_dict({"env": {"scenario": "basic", "max_episode_frames": 0, "frame_skip": 4},
                            "run": {"algo": "tinypg", "total_observations": 10**9, "epoch_observations": 400,
                                    "eval_observations": 100, "progress_interval_s": 0.5, "run_root": str(tmp_path)},
                            "tinypg": {"lr": 3e-3}, "service": {"port": base_port, "policy_service": False}})
    assert cfg.tinypg.lr == 3e-3 and cfg.to_dict()["tinypg"] == {"lr": 3e-3, "gamma": 0.9, "value_coef": 0.5}
    run_dir = tmp_path / "run"
    (run_dir / "checkpoints").mkdir(parents=True)
    (run_dir / "config.json").write_text(json.dumps(cfg.to_dict()))  # what the evaluator reads
    weights = WeightsLog()
    spec = obs_spec(cfg.env)
    learner = Learner(cfg, str(run_dir), spec, button_names(cfg.env), hooks=(weights,))
    assert isinstance(learner.trainer.model, SoftmaxPolicy)
    thread = threading.Thread(target=learner.run, daemon=True)
    thread.start()
    log = open(tmp_path / "actor.log", "w")
    actor = subprocess.Popen([sys.executable, "-m", "actor", "--learner", f"tcp://127.0.0.1:{base_port}",
                              "--workers", "1"], cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
    evaluated = lambda: glob.glob(str(run_dir / "**" / "*.eval.json"), recursive=True)  # noqa: E731
    try:
        wait_until(lambda: learner.trainer.updates >= 60 and len(learner.trainer.acted) >= 20 and evaluated(), 240,
                   "60 updates from the actor's chunks, 20 of them acted with weights sent, an epoch evaluated")
    finally:
        actor.terminate()
        actor.wait(30)
        learner.stopping = True
        thread.join(30)
    assert "1 game" in open(tmp_path / "actor.log").read()  # it joined the run
    assert learner.rejected.total == 0, learner.rejected.counts

    # the actor acted with this head: each behaviour log-probability it sent is the softmax of
    # SoftmaxPolicy, under the weights version the chunk names (or one before it, for the steps
    # played before that version arrived; the chunks of the first version it held may hold steps
    # played with the network it started with, before any weights came, and are left out)
    model = SoftmaxPolicy(cfg.net.arch, spec.history, spec.height, spec.width, spec.n_actions).eval()
    checked = at_version = 0
    first = min(version for version, *_ in learner.trainer.acted)
    for version, states, actions, sent in learner.trainer.acted:
        held = sorted((v for v in weights.versions if first <= v <= version), reverse=True)[:8]
        if version == first or not held or held[0] != version:
            continue
        mine = []
        for v in held:
            model.load_state_dict(weights.versions[v])
            with torch.no_grad():
                logits, _ = model(torch.from_numpy(states))
            mine.append(torch.log_softmax(logits, -1).gather(1, torch.from_numpy(actions)[:, None])[:, 0].numpy())
        close = np.abs(np.stack(mine) - sent[None]) < 1e-4
        assert close.any(axis=0).all(), (version, held, sent, mine)
        checked += len(sent)
        at_version += int(close[0].sum())
    assert checked >= 40 and at_version >= checked // 2, (checked, at_version)
    assert len(weights.versions) > 1  # the learner's updates went out as new versions

    # the evaluator, a process of its own, built the head from the epoch's checkpoint and played it
    result = json.loads(open(evaluated()[0]).read())
    assert result["algo"] == "tinypg" and len(result["episodes"]) >= 1, result
