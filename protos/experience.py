"""The frame layout of an `experience` chunk, shared by the actor that packs it and the learner
that unpacks it.

An episode is a stream of rendered frames. The first chunk of an episode (`first`) starts with
`history` frames: the first stack, collected with a random action. Then each agent step
contributes the `frames_per_step` = min(action_repeat, history) newest frames its action
produced, except a `terminal` last step, which contributes none (the game is over, there is no
next state). A `truncated` last step (time limit) keeps its frames: its next state exists and is
bootstrapped from.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from protos.codec import Message, ProtocolError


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


def check_experience(msg: Message, spec: ObsSpec, max_steps: int = 4096) -> None:
    """Raise ProtocolError unless the decoded chunk fits the run's observation spec."""
    m, a = msg.meta, msg.arrays
    n = m["n_steps"]
    if not 1 <= n <= max_steps:
        raise ProtocolError("bad_field", f"n_steps={n} outside [1, {max_steps}]")
    if m["terminal"] and m["truncated"]:
        raise ProtocolError("bad_field", "a step cannot be both terminal and truncated")
    frames = a["frames"]
    if frames.shape[1:] != (spec.height, spec.width):
        raise ProtocolError("bad_shape", f"frames are {frames.shape[1:]}, run uses {(spec.height, spec.width)}")
    want = expected_frames(n, m["first"], m["terminal"], spec)
    if frames.shape[0] != want:
        raise ProtocolError("bad_shape", f"{frames.shape[0]} frames for {n} steps, layout needs {want}")
    actions = a["actions"]
    if actions.size and (actions.min() < 0 or actions.max() >= spec.n_actions):
        raise ProtocolError("bad_value", f"action outside [0, {spec.n_actions})")
    for name in ("rewards", "raw_rewards", "behaviour_logp"):
        if name in a and not np.isfinite(a[name]).all():
            raise ProtocolError("bad_value", f"{name} not finite")
    if "behaviour_logp" in a and (a["behaviour_logp"] > 1e-6).any():
        raise ProtocolError("bad_value", "behaviour_logp must be <= 0")
    for name in ("lstm_h", "lstm_c"):
        if name in a:
            if a[name].shape != (spec.lstm_layers, spec.lstm_size):
                raise ProtocolError("bad_shape", f"{name} is {a[name].shape}")
            if not np.isfinite(a[name]).all():
                raise ProtocolError("bad_value", f"{name} not finite")
