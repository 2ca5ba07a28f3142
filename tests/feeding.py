"""Chunks fed to an algorithm's assembler or trainer as the learner feeds them: each through a
gate (learner/gate.py) that keeps the episode streams, without the actor table's checks."""
from __future__ import annotations

from learner.gate import BASE_ARRAYS, Gate, Rules

RECURRENT = BASE_ARRAYS + ("behaviour_logp", "lstm_h", "lstm_c")


class Fed:
    """add(msg): admit the message and apply it with apply(chunk) -> (result, tail); returns
    the result, raises the gate's refusal. The gate is as lenient as a run can be (64 games,
    chunks of up to 1024 steps) unless told otherwise."""

    def __init__(self, apply, spec, arrays=BASE_ARRAYS, games: int = 64, steps: int = 1024):
        self.apply = apply.add if hasattr(apply, "add") else apply
        self.gate = Gate(Rules(spec, tuple(arrays), games, steps, action_repeat=1000))

    def add(self, msg):
        return self.gate.through(msg, self.apply)

    @property
    def open(self):
        return self.gate.open
