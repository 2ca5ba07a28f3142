"""The actor's policy: the shared acting step (common/acting.py) over one stack at a time, with
the latest weights the actor received, and the recurrent state of the running episode."""
from __future__ import annotations

import numpy as np

from common.acting import acting_for
from common.networks import load_arrays


class Policy:
    """Acts with the newest weights it holds; before any arrive (version -1) an epsilon-greedy
    rule plays uniformly at random and a sampling rule samples its initial network."""

    def __init__(self, net: dict, seed: int):
        self.net_desc = net
        self.acting = acting_for(net, seed)
        self.model = self.acting.model
        self.recurrent = self.acting.recurrent
        self.version = -1
        self.epsilon = 1.0  # the learner's schedule (status and weights messages); a sampling rule ignores it
        self.state = self.acting.initial_state(1)

    def load(self, version: int, arrays: dict) -> None:
        """Wire arrays that must fit the network exactly (ValueError otherwise)."""
        load_arrays(self.model, arrays)
        self.version = version

    def begin_episode(self) -> None:
        self.state = self.acting.initial_state(1)  # recurrent state lives for one episode only

    def state_arrays(self):
        """The recurrent state as (layers=1, size) float32 arrays for the wire, or None."""
        if self.state is None:
            return None
        return tuple(np.array(s.numpy(), np.float32, copy=True) for s in self.state)

    def act(self, stack: np.ndarray) -> tuple[int, float | None]:
        """(action, its behaviour log-probability or None) for one (history, h, w) stack."""
        eps = 1.0 if self.version < 0 else self.epsilon
        step = self.acting.step(stack[None], self.state, epsilon=eps, outputs=False)
        self.state = step.state
        return int(step.actions[0]), None if step.logp is None else float(step.logp[0])

