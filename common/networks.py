"""The thesis's networks (section 4.1): a convolutional trunk over stacked frames, and heads.

Inputs are uint8 frame stacks (B, history, H, W); they are scaled to [0, 1] here, on the way
into the network, and nowhere else.
"""
from __future__ import annotations

import numpy as np
import torch
from torch import nn

# (out_channels, kernel, stride) per conv layer, then the fully connected width.
ARCHS = {
    "mnih2013": ([(16, 8, 4), (32, 4, 2)], 256),  # Mnih et al. 2013, the thesis's "two-layer CNN"
    "nature": ([(32, 8, 4), (64, 4, 2), (64, 3, 1)], 512),  # Mnih et al. 2015
}


class ConvTrunk(nn.Module):
    def __init__(self, arch: str, in_channels: int, height: int, width: int):
        super().__init__()
        convs, hidden = ARCHS[arch]
        layers, c = [], in_channels
        for out, k, s in convs:
            layers += [nn.Conv2d(c, out, k, s), nn.ReLU()]
            c = out
        self.conv = nn.Sequential(*layers, nn.Flatten())
        with torch.no_grad():
            n = self.conv(torch.zeros(1, in_channels, height, width)).shape[1]
        self.fc = nn.Sequential(nn.Linear(n, hidden), nn.ReLU())
        self.out_dim = hidden

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        x = frames.float() / 255.0
        return self.fc(self.conv(x))


class QNetwork(nn.Module):
    """Q-values for all actions at once, from a state alone (DQN, thesis 4.1)."""

    def __init__(self, arch: str, history: int, height: int, width: int, n_actions: int):
        super().__init__()
        self.trunk = ConvTrunk(arch, history, height, width)
        self.head = nn.Linear(self.trunk.out_dim, n_actions)

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        return self.head(self.trunk(frames))


def build_network(algo: str, net: dict) -> nn.Module:
    """`net` is the description sent in welcome/weights messages."""
    if algo == "dqn":
        return QNetwork(net["arch"], net["history"], net["height"], net["width"], net["n_actions"])
    raise ValueError(f"unknown algorithm {algo!r}")


def to_arrays(module: nn.Module) -> dict:
    """Parameters and buffers as float32 numpy arrays, for the wire."""
    return {k: v.detach().cpu().numpy().astype(np.float32, copy=False) for k, v in module.state_dict().items()}


def load_arrays(module: nn.Module, arrays: dict) -> None:
    """Load wire arrays, which must match the module's names and shapes exactly."""
    own = module.state_dict()
    if set(arrays) != set(own):
        missing, extra = sorted(set(own) - set(arrays)), sorted(set(arrays) - set(own))
        raise ValueError(f"weights do not fit the network: missing {missing[:3]}, unexpected {extra[:3]}")
    for k, v in own.items():
        if tuple(arrays[k].shape) != tuple(v.shape):
            raise ValueError(f"weights do not fit the network: {k} is {arrays[k].shape}, needs {tuple(v.shape)}")
        if not np.isfinite(arrays[k]).all():
            raise ValueError(f"weights hold non-finite values in {k}")
    module.load_state_dict({k: torch.from_numpy(np.array(a, copy=True)) for k, a in arrays.items()})
