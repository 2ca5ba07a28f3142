"""The actor's policy: epsilon-greedy over the Q-network, with the latest weights it received."""
from __future__ import annotations

import numpy as np
import torch

from common.networks import build_network, load_arrays


def make_policy(algo: str, net: dict, seed: int):
    return SampledLSTMPolicy(net, seed) if algo == "a3c" else EpsilonGreedy(algo, net, seed)


class EpsilonGreedy:
    def __init__(self, algo: str, net: dict, seed: int):
        self.net_desc = net
        self.model = build_network(algo, net).eval()
        self.n_actions = net["n_actions"]
        self.version = -1  # no weights yet: act at random
        self.epsilon = 1.0
        self._rng = np.random.default_rng(seed)

    def load(self, version: int, arrays: dict) -> None:
        load_arrays(self.model, arrays)
        self.version = version

    def begin_episode(self) -> None:
        pass  # no recurrent state

    def state_arrays(self):
        return None

    def act(self, stack: np.ndarray) -> tuple[int, None]:
        """(action, None): epsilon-greedy has no behaviour probability worth sending."""
        if self.version < 0 or self._rng.random() < self.epsilon:
            return int(self._rng.integers(self.n_actions)), None
        with torch.inference_mode():
            q = self.model(torch.from_numpy(stack).unsqueeze(0))
        return int(q.argmax(1).item()), None


class SampledLSTMPolicy:
    """LSTM-A3C acting (thesis 4.2): sample from the softmax policy, carry the LSTM state through
    the running episode only (reset at its start), and report what the learner needs: the
    behaviour log-probability of each action and the state at a rollout's start."""

    def __init__(self, net: dict, seed: int):
        self.net_desc = net
        self.model = build_network("a3c", net).eval()
        self.version = -1
        self.epsilon = 0.0  # unused: A3C explores by sampling
        self._gen = torch.Generator().manual_seed(seed)
        self.state = self.model.initial_state(1)

    def load(self, version: int, arrays: dict) -> None:
        load_arrays(self.model, arrays)
        self.version = version

    def begin_episode(self) -> None:
        self.state = self.model.initial_state(1)

    def state_arrays(self) -> tuple:
        """The current LSTM state as (layers=1, size) float32 arrays, for the wire."""
        return self.state[0].numpy().astype(np.float32).copy(), self.state[1].numpy().astype(np.float32).copy()

    def act(self, stack: np.ndarray) -> tuple[int, float]:
        """(action, its log-probability), sampled; before any weights arrive, from the initial ones."""
        with torch.inference_mode():
            logits, _, self.state = self.model(torch.from_numpy(stack)[None, None], self.state)
            log_probs = torch.log_softmax(logits[0, 0], -1)
            action = int(torch.multinomial(log_probs.exp(), 1, generator=self._gen).item())
        return action, float(log_probs[action])
