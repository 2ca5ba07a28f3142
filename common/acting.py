"""Acting: one batched step from observation stacks to actions, for every role that acts.

Actors (one stack at a time), evaluation, `watch` and the policy service (a batch of clients'
stacks) all call the same `step`, so a served action is the action an actor would take.
Which rule acts follows from the network's head, never from an algorithm's name:

- `q` and `dueling` (DQN): epsilon-greedy over the Q-values (thesis 4.1, 5.4); when every stack of a batch
  explores and no outputs are wanted, no forward pass is made (random play is nearly free).
- `lstm_actor_critic` (A3C): sample the softmax policy (or take its most probable action), and
  carry the LSTM state from step to step (thesis 4.2); the behaviour log-probability of each
  chosen action is returned for the learner's off-policy checks.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from common.networks import build_network


@dataclass
class Step:
    actions: np.ndarray  # (n,) int64
    logp: np.ndarray | None = None  # (n,) float32 log-probability of each chosen action (sampling rules; q on request)
    outputs: dict = field(default_factory=dict)  # q (n, A), or probs (n, A) and value (n,), float32
    state: tuple | None = None  # recurrent state after the step: (h, c), each (n, size)


class QActing:
    """Epsilon-greedy over a Q-network."""

    recurrent = False

    def __init__(self, model: torch.nn.Module, seed: int):
        self.model = model
        self.n_actions = model.n_actions
        self._rng = np.random.default_rng(seed)

    def initial_state(self, n: int = 1):
        return None

    def step(self, stacks: np.ndarray, state=None, epsilon=0.0, greedy=None, outputs: bool = True,
             logp: bool = False) -> Step:
        """stacks (n, history, h, w) uint8; epsilon a float or (n,) exploration rates; greedy is
        ignored (epsilon 0 is greedy); logp: also the probability of each chosen action under
        the epsilon-greedy rule, eps / A + (1 - eps) for the greedy action (a learner that asks
        for behaviour_logp)."""
        n = len(stacks)
        eps = np.broadcast_to(np.asarray(epsilon, np.float64), (n,))
        uniform = bool((eps >= 1.0).all())
        # epsilon 1 explores without a draw to decide it (the random stream of a uniform policy
        # is then one integer per step, as it always was)
        explore = np.ones(n, bool) if uniform else self._rng.random(n) < eps
        if explore.all() and not outputs and (uniform or not logp):
            actions = self._rng.integers(self.n_actions, size=n)
            return Step(actions, np.full(n, -np.log(self.n_actions), np.float32) if logp else None)
        with torch.inference_mode():
            q = self.model(_on(self.model, stacks)).float().cpu()
        best = q.argmax(1).numpy().astype(np.int64)
        actions = best.copy()
        if explore.any():
            actions[explore] = self._rng.integers(self.n_actions, size=int(explore.sum()))
        chosen = None
        if logp:
            e = np.minimum(eps, 1.0)
            chosen = np.log(e / self.n_actions + (1.0 - e) * (actions == best)).astype(np.float32)
        return Step(actions, chosen, outputs={"q": q.numpy().astype(np.float32)} if outputs else {})


class LSTMActing:
    """Sampling an LSTM actor-critic's softmax policy, one time step for the batch."""

    recurrent = True

    def __init__(self, model: torch.nn.Module, seed: int):
        self.model = model
        self._gen = torch.Generator().manual_seed(seed)

    def initial_state(self, n: int = 1) -> tuple:
        return self.model.initial_state(n)

    def step(self, stacks: np.ndarray, state=None, epsilon=0.0, greedy=None, outputs: bool = True,
             logp: bool = True) -> Step:
        """state (h, c) before the step, each (n, size), or None for fresh episodes; greedy
        (n,) bool takes the most probable action instead of a sample; epsilon is ignored (the
        policy explores by sampling; the log-probabilities always come). The trunk and the LSTM see the batch as one time step,
        exactly as the learner recomputes a rollout of one actor (bit for bit at n = 1)."""
        n = len(stacks)
        state = self.model.initial_state(n) if state is None else state
        with torch.inference_mode():
            logits, values, new_state = self.model(_on(self.model, stacks)[None], state)
            # sampled on the CPU, whatever the model's device: one random stream for every device
            log_probs = torch.log_softmax(logits[0].float(), -1).cpu()
            probs = log_probs.exp()
            actions = torch.multinomial(probs, 1, generator=self._gen)[:, 0]
            if greedy is not None and np.any(greedy):
                actions = torch.where(torch.from_numpy(np.asarray(greedy, bool)), probs.argmax(-1), actions)
            logp = log_probs.gather(1, actions[:, None])[:, 0]
        out = {"probs": probs.numpy().astype(np.float32), "value": values[0].float().cpu().numpy()} if outputs else {}
        return Step(actions.numpy().astype(np.int64), logp.numpy().astype(np.float32), out, new_state)


def _on(model: torch.nn.Module, stacks: np.ndarray) -> torch.Tensor:
    """Observation stacks as a tensor on the model's device (no copy on the CPU)."""
    x = torch.from_numpy(np.ascontiguousarray(stacks))
    device = next(model.parameters()).device
    return x if device.type == "cpu" else x.to(device, non_blocking=False)


ACTING = {"q": QActing, "dueling": QActing, "lstm_actor_critic": LSTMActing}  # by the network description's head


def acting_for(net: dict, seed: int, model: torch.nn.Module | None = None):
    """The acting rule of a network description, over `model` (default: a new network built
    from the description, in eval mode)."""
    model = build_network(net).eval() if model is None else model
    return ACTING[net["head"]](model, seed)
