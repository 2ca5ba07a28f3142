"""The actor's policy: epsilon-greedy over the Q-network, with the latest weights it received."""
from __future__ import annotations

import numpy as np
import torch

from common.networks import build_network, load_arrays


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

    def act(self, stack: np.ndarray) -> int:
        if self.version < 0 or self._rng.random() < self.epsilon:
            return int(self._rng.integers(self.n_actions))
        with torch.inference_mode():
            q = self.model(torch.from_numpy(stack).unsqueeze(0))
        return int(q.argmax(1).item())
