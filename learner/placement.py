"""Where a learner runs, resolved once before anything is built: its place in a learner group
(learner/lockstep.py), the ports it binds and the device it computes on. The settings say what
was asked (`--service.port`, `--run.device`); a `Placement` says what this process got, and is
passed down to every part that binds or computes, so none of them reads the settings for it
again, and nothing writes them back.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

from common import devices
from common.config import Config
from learner import lockstep


@dataclass(frozen=True)
class Ports:
    """The ports this learner binds: control P, experience P+1, weights P+2, the policy service
    P+3 (protos/PROTOCOL.md), and the metrics port (0: none). A rank r of a group binds
    --service.port + r * --group.port_stride, and its metrics port likewise."""

    control: int
    metrics: int = 0

    @property
    def experience(self) -> int:
        return self.control + 1

    @property
    def weights(self) -> int:
        return self.control + 2

    @property
    def policy(self) -> int:
        return self.control + 3

    @classmethod
    def of(cls, cfg: Config, where: lockstep.Place | None = None) -> "Ports":
        rank, metrics = 0 if where is None else where.rank, cfg.service.metrics_port
        return cls(lockstep.rank_port(cfg, rank), lockstep.rank_port(cfg, rank, metrics) if metrics else 0)


@dataclass(frozen=True)
class Placement:
    ports: Ports
    device: devices.Resolved
    where: lockstep.Place | None = None  # None: a single learner

    @property
    def rank(self) -> int:
        return 0 if self.where is None else self.where.rank


def place(cfg: Config, where: lockstep.Place | None = None, env=os.environ) -> Placement:
    """This learner's ports and device (a ConfigError for a device this host lacks). The ranks of
    a group on one host that ask for CUDA without naming a device take one GPU each, by their
    LOCAL_RANK (torchrun's), as many as the host has."""
    device = devices.resolve(cfg.run.device)
    if where is not None and device.cuda and ":" not in cfg.run.device:
        import torch

        local = int(env.get("LOCAL_RANK", where.rank)) % max(1, torch.cuda.device_count())
        device = devices.resolve(f"cuda:{local}")
    return Placement(Ports.of(cfg, where), device, where)

