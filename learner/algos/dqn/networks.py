"""DQN's heads over the thesis's convolutional trunk (common/networks.py): Q-values for every
action (thesis 4.1), or a dueling head (not in the thesis). Registered by plugin.py as the
heads `q` and `dueling`."""
from __future__ import annotations

import torch
from torch import nn

from common.networks import ConvTrunk


class QNetwork(nn.Module):
    """Q-values for all actions at once, from a state alone (DQN, thesis 4.1)."""

    recurrent = False

    def __init__(self, arch: str, history: int, height: int, width: int, n_actions: int,
                 normalize_input: bool = False):
        super().__init__()
        self.n_actions = n_actions
        self.trunk = ConvTrunk(arch, history, height, width, normalize_input)
        self.head = nn.Linear(self.trunk.out_dim, n_actions)

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        return self.head(self.trunk(frames))


class DuelingQNetwork(nn.Module):
    """Q-values as a state value plus each action's advantage over the mean advantage
    (Wang et al. 2016), over the same trunk: Q(s, a) = V(s) + A(s, a) - mean_a' A(s, a').
    Not in the thesis: `--dqn.dueling true`."""

    recurrent = False

    def __init__(self, arch: str, history: int, height: int, width: int, n_actions: int,
                 normalize_input: bool = False):
        super().__init__()
        self.n_actions = n_actions
        self.trunk = ConvTrunk(arch, history, height, width, normalize_input)
        self.value = nn.Linear(self.trunk.out_dim, 1)
        self.advantage = nn.Linear(self.trunk.out_dim, n_actions)

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        x = self.trunk(frames)
        a = self.advantage(x)
        return self.value(x) + a - a.mean(dim=1, keepdim=True)
