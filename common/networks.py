"""The thesis's convolutional trunk over stacked frames (section 4.1), and the registry of the
heads built on it: a network description names its head, which an algorithm's folder (or a
plugin, common/plugins.py) registers with the rule that acts with it. The heads themselves live
with their algorithms (learner/algos/dqn/networks.py, learner/algos/a3c/networks.py).

Inputs are uint8 frame stacks (B, history, H, W); they are scaled to [0, 1] in the trunk, on
the way into the network, and nowhere else.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch
from torch import nn

from common import plugins

# (out_channels, kernel, stride) per conv layer, then the fully connected width.
ARCHS = {
    "mnih2013": ([(16, 8, 4), (32, 4, 2)], 256),  # Mnih et al. 2013, the thesis's "two-layer CNN"
    "nature": ([(32, 8, 4), (64, 4, 2), (64, 3, 1)], 512),  # Mnih et al. 2015
}


class InputNorm(nn.Module):
    """Each input pixel at its running mean 0 and standard deviation 1, clipped to +-5 (Sample
    Factory's normalize_input): a static background goes to 0 and what moves stands out. The
    statistics are buffers, so they travel with the weights; only `observe` changes them, which
    the learner calls with the frames of each update (never padding, never a target's)."""

    CLIP = 5.0

    def __init__(self, shape: tuple):
        super().__init__()
        self.register_buffer("mean", torch.zeros(shape))
        self.register_buffer("var", torch.ones(shape))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))  # exact past 2^24 frames

    @torch.no_grad()
    def observe(self, frames: torch.Tensor | None, reduce: Callable | None = None) -> None:
        """Fold a batch of uint8 stacks (N, history, H, W) into the statistics (Chan et al.'s
        parallel update of mean and variance). The batch's moments come from sums of the raw
        values, since torch's var over the batch dimension is ten times slower. reduce: a
        learner group's sum over its ranks (learner/algos/group.py), so that every rank folds in
        the union of their batches; frames None: a rank of a group with no batch this update."""
        if frames is None:
            n, total_raw = 0, torch.zeros(self.mean.shape, dtype=torch.float64, device=self.mean.device)
            squares = torch.zeros_like(total_raw)
        else:
            n, raw = frames.shape[0], frames.float()
            total_raw, squares = raw.sum(0).double(), (raw * raw).sum(0).double()
        if reduce is not None:
            packed = reduce(torch.cat([total_raw.reshape(-1), squares.reshape(-1),
                                       torch.tensor([float(n)], dtype=torch.float64, device=total_raw.device)]))
            k = total_raw.numel()
            total_raw, squares, n = packed[:k].view_as(total_raw), packed[k:2 * k].view_as(squares), int(packed[-1])
        if n == 0:
            return
        mean = total_raw.div_(255.0 * n)
        var = squares.div_(255.0 ** 2 * n).sub_(mean * mean).clamp_(min=0.0)
        count = self.count  # a tensor on the frames' device: no wait for a GPU here
        total = count + n
        delta = mean - self.mean.double()
        self.var.copy_((self.var.double() * count + var * n + delta * delta * (count * n / total)) / total)
        self.mean.add_((delta * (n / total)).float())
        self.count.copy_(total)

    def forward(self, x: torch.Tensor, in_place: bool = False) -> torch.Tensor:
        """Raw pixel values as floats (ConvTrunk.inputs) -> clip((x / 255 - mean) /
        sqrt(var + 1e-5), -5, 5), as one scale and shift, in x itself if in_place (otherwise
        x is left as it is: networks may share it). A variance below 0 (only from a broken or
        hostile sender) reads as 0, never as NaN."""
        inv_std = torch.rsqrt(self.var.clamp(min=0.0) + 1e-5)
        scale = inv_std / 255.0
        x = (x.mul_(scale) if in_place else x.mul(scale)).add_(-self.mean * inv_std)  # x's memory layout
        return x.clamp_(-self.CLIP, self.CLIP)


class ConvTrunk(nn.Module):
    def __init__(self, arch: str, in_channels: int, height: int, width: int, normalize_input: bool = False):
        super().__init__()
        self.norm = InputNorm((in_channels, height, width)) if normalize_input else None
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

    def observe(self, frames: torch.Tensor | None, reduce: Callable | None = None) -> None:
        """Fold the frames of an update into the input statistics (a no-op without them);
        reduce and frames None: InputNorm.observe."""
        if self.norm is not None:
            self.norm.observe(frames, reduce)

    @staticmethod
    def inputs(frames: torch.Tensor) -> torch.Tensor:
        """uint8 stacks (N, history, H, W) -> their raw values as floats, channels-last (each
        pixel's history side by side): oneDNN's convolutions, above all their backward pass,
        run 1.7-2.4x faster in that layout here, with the same numbers (BENCHMARKS.md). The
        change of layout is most of this copy's cost, so two networks that read the same
        stacks (DQN's online and target networks on the next states) share one."""
        return frames.float().contiguous(memory_format=torch.channels_last)

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        """uint8 stacks (N, history, H, W), or `inputs` of them, -> features (N, out_dim); the
        flattened features keep the usual order. Shared inputs are not written to."""
        own = frames.dtype == torch.uint8
        x = self.inputs(frames) if own else frames
        if self.norm is not None:
            x = self.norm(x, in_place=own)
        else:
            x = x.div_(255.0) if own else x.div(255.0)  # in place in its own copy: one float copy, not two
        return self.fc(self.conv(x))


SIZES = ("history", "height", "width", "n_actions")


@dataclass(frozen=True)
class Head:
    """A network description's `head`: the network it names and the rule that acts with it.
    The network is built as network(arch, history, height, width, n_actions, **sizes) (and
    normalize_input=True where the description asks for it); `sizes` are the integer fields a
    description of this head carries beyond SIZES (A3C's lstm_size); the acting rule is built
    as acting(model, seed) (common/acting.py)."""

    name: str
    network: type
    acting: type
    sizes: tuple = ()


_HEADS: dict = {}  # name -> Head, registered by the algorithms' folders and plugins


def register_head(name: str, network: type, acting: type, sizes: tuple = ()) -> None:
    """Add a head (an algorithm's folder or a plugin does, in every process that builds it).
    Registering the same one again is a no-op; another under a name taken is a ValueError."""
    head = Head(name, network, acting, tuple(sizes))
    if _HEADS.get(name, head) != head:
        raise ValueError(f"a head named {name!r} is registered already")
    _HEADS[name] = head


def unregister_head(name: str) -> None:
    """Undo register_head (a test's or a plugin's)."""
    _HEADS.pop(name, None)


def head(name) -> Head:
    """The registered head of that name (the process's plugins are loaded first if it is not
    known yet); ValueError for a name no plugin registers."""
    if name not in _HEADS:
        plugins.load()
    try:
        return _HEADS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown head {name!r:.80}; known: {', '.join(_HEADS) or 'none'} (heads are registered by "
                         "plugins, common/plugins.py: an installed doomfleet older than its entry points needs "
                         "`pip install -e .` again)") from None


def known_heads() -> tuple:
    plugins.load()
    return tuple(_HEADS)


def check_description(net) -> dict:
    """A network description from the wire or a checkpoint, checked before anything is built
    from it: {"arch", "head", "history", "height", "width", "n_actions"} and the sizes its head
    declares (A3C's "lstm_size"); optionally "normalize_input" (a bool). Raises ValueError."""
    if not isinstance(net, dict) or net.get("arch") not in ARCHS or type(net.get("head")) is not str:
        raise ValueError(f"bad network description {net!r:.300}: arch must be one of {', '.join(ARCHS)}, "
                         "head the name of one")
    try:
        sizes = SIZES + head(net["head"]).sizes
    except ValueError as e:
        raise ValueError(f"bad network description {net!r:.300}: {e}") from None
    if not all(type(net.get(k)) is int and 0 < net[k] < 8192 for k in sizes):
        raise ValueError(f"bad network description {net!r:.300}: {', '.join(sizes)} must be integers in 1..8191")
    if type(net.get("normalize_input", False)) is not bool:
        raise ValueError(f"bad network description {net!r:.300}: normalize_input must be true or false")
    return net


def build_network(net: dict) -> nn.Module:
    """The network a description (sent in welcome, weights and policy_info messages, and kept
    in checkpoints) names; raises ValueError for one that names none."""
    check_description(net)
    h = head(net["head"])
    extra = {k: net[k] for k in h.sizes}
    if net.get("normalize_input", False):
        extra["normalize_input"] = True
    return h.network(net["arch"], net["history"], net["height"], net["width"], net["n_actions"], **extra)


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
