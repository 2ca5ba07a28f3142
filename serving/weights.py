"""The policy server's weights: the newest version handed in, from any thread (the learner's
broadcasts beside it, or a checkpoint), and the model built from them for the acting rule. A
version handed in is copied at once (on its own device: a GPU learner's stay on the GPU) and
loaded into a model only when the next request needs it, so a learner broadcasting twice a
second pays only for the copy.
"""
from __future__ import annotations

import threading

import torch

from common.networks import build_network


class Weights:
    def __init__(self, net: dict, device: torch.device, acting):
        """acting: the acting rule (common/acting.py) whose model each new version replaces;
        device: where the models are built."""
        self.net, self.device, self.acting = net, device, acting
        self.model = None
        self.version = self._model_version = 0  # the newest handed in; the model's
        self._pending = None  # a copy handed in, not yet in a model
        self._lock = threading.Lock()

    def set(self, version: int, state_dict: dict) -> None:
        copy = {k: v.detach().clone() for k, v in state_dict.items()}
        with self._lock:
            self._pending, self.version = copy, version

    def ready(self) -> bool:
        """Whether any weights were handed in yet."""
        return self.model is not None or self._pending is not None

    def current(self):
        """(model, its version), the newest handed in built first."""
        with self._lock:
            pending, version = self._pending, self.version
            self._pending = None
        if pending is not None:
            model = build_network(self.net).to(self.device).eval()
            model.load_state_dict(pending)
            self.model, self._model_version = model, version
            self.acting.model = model
        return self.model, self._model_version
