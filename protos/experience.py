"""The frame layout of an `experience` chunk, shared by the actor that packs it and the learner
that unpacks it.

An episode is a stream of rendered frames. The first chunk of an episode (`first`) starts with
`history` frames: the first stack, collected with a random action. Then each agent step
contributes the `frames_per_step` = min(action_repeat, history) newest frames its action
produced, except a `terminal` last step, which contributes none (the game is over, there is no
next state). A `truncated` last step (time limit) keeps its frames: its next state exists and is
bootstrapped from.

The learner's gate (learner/gate.py) checks a chunk against this layout and the run's spec.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ObsSpec:
    height: int
    width: int
    history: int
    frames_per_step: int
    n_actions: int
    lstm_layers: int = 0
    lstm_size: int = 0


def expected_frames(n_steps: int, first: bool, terminal: bool, spec: ObsSpec) -> int:
    return spec.history * int(first) + spec.frames_per_step * (n_steps - int(terminal))
