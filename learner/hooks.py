"""What runs beside the learner's loop: a hook binds its own sockets on the learner's context
(behind its CURVE authenticator), runs while the learner runs, and is handed every weights
broadcast. The policy service (serving/hook.py) is one; it implements this Protocol without
importing it (serving does not depend on the learner)."""
from __future__ import annotations

from typing import Protocol, runtime_checkable

import zmq
from torch import nn


@runtime_checkable
class Hook(Protocol):
    def bind(self, ctx: zmq.Context, host: str, curve=None) -> None:
        """Bind its sockets (curve: the learner's CURVE server keys, or None)."""

    def start(self) -> None:
        """Start serving (a thread of its own: the learner's loop must not wait on it)."""

    def on_weights(self, version: int, model: nn.Module) -> None:
        """A new weights version was broadcast (copy what is needed: the model goes on training)."""

    def metrics(self) -> dict:
        """Figures for the learner's metrics row, under a prefix of its own (the policy service: policy/)."""

    def stop(self) -> None:
        ...
