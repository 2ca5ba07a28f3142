"""Acting: one batched step from observation stacks to actions, for every role that acts.

Actors (one stack at a time), evaluation, `watch` and the policy service (a batch of clients'
stacks) all call the same `step`, so a served action is the action an actor would take.
Which rule acts follows from the network's head (common/networks.py's registry), never from an
algorithm's name; each algorithm's folder registers its heads with their rule (DQN's
epsilon-greedy, learner/algos/dqn/acting.py; A3C's sampling, learner/algos/a3c/acting.py).

An acting rule is built as rule(model, seed) and has:

- `recurrent`: whether it carries a state from step to step (then `initial_state(n)` makes
  one for n stacks, a tuple of tensors whose first dimension is the stack);
- `step(stacks, state=None, epsilon=0.0, greedy=None, outputs=True, logp=False) -> Step`:
  epsilon a float or (n,) rates for a rule that explores so, greedy (n,) bool for a rule that
  samples; outputs: the network's outputs wanted too; logp: the chosen actions'
  log-probabilities wanted (a rule that gets them anyway returns them always);
- `gives`: the arrays beyond the base four (protos/settings.py) it can fill for a chunk, each
  with the step option it takes: "logp" (Step.logp), "outputs" (Step.outputs) or "state" (the
  state before a chunk's first step);
- `sends`: what it sends a learner whose welcome lists no arrays (protocol 3's first actors);
- `eval_epsilon(cfg)`: its exploration while evaluated when none is given (`doomfleet
  evaluate` and `watch` without --epsilon), read from the run's config;
- `export` (optional): how `doomfleet export` writes its network to ONNX and LocalPolicy acts
  with it: {"acting": "epsilon_greedy" or "softmax", "outputs": the network's outputs by name,
  "state": the recurrent state's parts by name (a recurrent head)}; a head without it is not
  exported.

`uniform`, every action equally likely and no network to compute, is the one rule here: what
an evaluator plays without weights, and the random baseline's (learner/algos/baseline.py).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from common.networks import build_network, head, register_head


@dataclass
class Step:
    actions: np.ndarray  # (n,) int64
    logp: np.ndarray | None = None  # (n,) float32 log-probability of each chosen action (sampling rules; q on request)
    outputs: dict = field(default_factory=dict)  # the network's, by name: q (n, A), or probs (n, A) and value (n,), float32
    state: tuple | None = None  # recurrent state after the step: a tuple of tensors, each (n, ...)


class Acting:
    """Defaults of an acting rule's declarations (a rule need not derive from it)."""

    recurrent = False
    gives: dict = {}
    sends: tuple = ()

    @staticmethod
    def eval_epsilon(cfg) -> float:
        return 0.0

    def initial_state(self, n: int = 1):
        return None


class UniformActing(Acting):
    """Every action equally likely, drawn from the seed's stream: one integer per stack and
    step, no forward pass (the stream an epsilon-greedy rule at epsilon 1 draws)."""

    gives = {"behaviour_logp": "logp"}

    def __init__(self, model: torch.nn.Module, seed: int):
        self.model = model
        self.n_actions = model.n_actions
        self._rng = np.random.default_rng(seed)

    def step(self, stacks: np.ndarray, state=None, epsilon=0.0, greedy=None, outputs: bool = True,
             logp: bool = False) -> Step:
        n = len(stacks)
        actions = self._rng.integers(self.n_actions, size=n)
        return Step(actions, np.full(n, -np.log(self.n_actions), np.float32) if logp else None)


class NoNetwork(torch.nn.Module):
    """The `uniform` head's network: nothing to compute, nothing to load."""

    recurrent = False

    def __init__(self, arch: str, history: int, height: int, width: int, n_actions: int, normalize_input: bool = False):
        super().__init__()
        self.n_actions = n_actions


register_head("uniform", NoNetwork, UniformActing)


def as_input(model: torch.nn.Module, stacks: np.ndarray) -> torch.Tensor:
    """Observation stacks as a tensor on the model's device (no copy on the CPU)."""
    x = torch.from_numpy(np.ascontiguousarray(stacks))
    device = next(model.parameters()).device
    return x if device.type == "cpu" else x.to(device, non_blocking=False)


def rule_of(net: dict) -> type:
    """The acting rule's class of a network description's head (ValueError for an unknown one)."""
    return head(net.get("head") if isinstance(net, dict) else None).acting


def acting_for(net: dict, seed: int, model: torch.nn.Module | None = None):
    """The acting rule of a network description, over `model` (default: a new network built
    from the description, in eval mode)."""
    model = build_network(net).eval() if model is None else model
    return rule_of(net)(model, seed)
