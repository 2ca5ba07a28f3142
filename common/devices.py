"""Which torch device a learner (or a policy service) computes on: `--run.device`.

`auto` takes CUDA when this torch sees a CUDA device, else the CPU; `cpu`; `cuda` or `cuda:N`.
Asking for CUDA on a host or a torch build without it is a ConfigError at once, with what to do,
never a fall-back: a user who asked for a GPU and got a CPU would learn it an hour later.
Actors always act on the CPU (their batch is a few stacks).
"""
from __future__ import annotations

import contextlib
import logging
import re
from dataclasses import dataclass

import torch

from common.config import ConfigError

SPEC = re.compile(r"^(auto|cpu|cuda(:\d{1,3})?)$")


@dataclass(frozen=True)
class Resolved:
    device: torch.device
    why: str  # one line for the log: what was asked, what it gave

    @property
    def cuda(self) -> bool:
        return self.device.type == "cuda"


def _cuda_count() -> int:
    try:
        return torch.cuda.device_count() if torch.cuda.is_available() else 0
    except (RuntimeError, AssertionError):  # a driver that cannot be initialised
        return 0


def resolve(spec: str, flag: str = "--run.device") -> Resolved:
    """The device `spec` names, or a ConfigError saying why it cannot be had here."""
    if not isinstance(spec, str) or not SPEC.match(spec):
        raise ConfigError(f"{flag} must be auto, cpu, cuda or cuda:N, got {spec!r}")
    count = _cuda_count()
    if spec == "auto":
        if count:
            dev = torch.device("cuda", 0)
            return Resolved(dev, f"{flag} auto: {dev} ({torch.cuda.get_device_name(dev)})")
        return Resolved(torch.device("cpu"), f"{flag} auto: the CPU (this torch {torch.__version__} sees no CUDA device)")
    if spec == "cpu":
        return Resolved(torch.device("cpu"), f"{flag} cpu")
    index = int(spec.split(":")[1]) if ":" in spec else 0
    if not count:
        build = "a CPU-only build" if torch.version.cuda is None else f"built for CUDA {torch.version.cuda}, no device visible"
        raise ConfigError(f"{flag} {spec}: this torch {torch.__version__} ({build}) sees no CUDA device; use "
                          f"{flag} cpu (or auto, which falls back to the CPU), or install a CUDA build of torch on "
                          f"a host with an NVIDIA GPU (CUDA_VISIBLE_DEVICES may hide it)")
    if index >= count:
        raise ConfigError(f"{flag} {spec}: this host has {count} CUDA device{'s' if count > 1 else ''} "
                          f"(cuda:0..cuda:{count - 1})")
    dev = torch.device("cuda", index)
    return Resolved(dev, f"{flag} {spec}: {dev} ({torch.cuda.get_device_name(dev)})")


def to_host(obj):
    """obj with every tensor in it (in dicts, lists, tuples) detached and on the CPU: what a
    checkpoint holds, so that a GPU run's checkpoint loads on a CPU-only host. CPU tensors are
    returned as they are (no copy)."""
    if isinstance(obj, torch.Tensor):
        return obj.detach().cpu()
    if isinstance(obj, dict):
        return {k: to_host(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return type(obj)(to_host(v) for v in obj)
    return obj


def prepare(resolved: Resolved, amp: bool) -> Resolved:
    """The learner's device (resolved once, learner/placement.py) with --run.amp's kernels
    enabled; the log line says which."""
    enable_fast_math(resolved, amp)
    note = (", --run.amp: bfloat16 autocast and TF32" if resolved.cuda else
            " (--run.amp applies on CUDA only: exact float32 here)") if amp else ""
    logging.getLogger("learner").info("learner on %s%s", resolved.why, note)
    return resolved


def enable_fast_math(resolved: Resolved, amp: bool) -> None:
    """--run.amp on CUDA: TF32 for the float32 matrix products and convolutions that autocast
    leaves in float32 (and the LSTM, which runs in float32). Nothing on the CPU (its path keeps
    exact float32)."""
    if resolved.cuda and amp:
        torch.backends.cuda.matmul.allow_tf32 = True
        torch.backends.cudnn.allow_tf32 = True


def autocast(resolved: Resolved, amp: bool):
    """The context an update's forward passes run in: bfloat16 autocast with --run.amp on
    CUDA (losses and optimizer state stay float32), else nothing."""
    if resolved.cuda and amp:
        return torch.autocast("cuda", dtype=torch.bfloat16)
    return contextlib.nullcontext()
