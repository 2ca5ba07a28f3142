"""The frame layout of experience chunks and the learner's check of a decoded chunk."""
from __future__ import annotations

import numpy as np
import pytest

from protos import Message, ProtocolError, decode, encode
from protos.experience import ObsSpec, check_experience, expected_frames

SPEC = ObsSpec(height=6, width=8, history=6, frames_per_step=6, n_actions=7)
RSPEC = ObsSpec(height=6, width=8, history=6, frames_per_step=6, n_actions=7, lstm_layers=1, lstm_size=4)


def chunk(n_steps=3, first=False, terminal=False, truncated=False, spec=SPEC, n_frames=None,
          frame_hw=None, **arrays):
    if n_frames is None:
        n_frames = expected_frames(n_steps, first, terminal, spec)
    hw = frame_hw or (spec.height, spec.width)
    a = {
        "frames": np.zeros((n_frames, *hw), np.uint8),
        "actions": np.arange(n_steps, dtype=np.int32) % spec.n_actions,
        "rewards": np.zeros(n_steps, np.float32),
        "raw_rewards": np.zeros(n_steps, np.float32),
    }
    a.update(arrays)
    meta = {
        "actor_id": "a", "episode_id": 1, "seq": 0, "first": first, "terminal": terminal,
        "truncated": truncated, "n_steps": n_steps, "policy_version": 0, "chunk": 0,
    }
    return Message("experience", meta, a)


def reason(msg, spec=SPEC, **kw):
    with pytest.raises(ProtocolError) as info:
        check_experience(msg, spec, **kw)
    return info.value.reason


# --------------------------------------------------------------------------------------------
# expected_frames: the layout
# --------------------------------------------------------------------------------------------

def test_middle_chunk_has_frames_per_step_frames_per_step():
    assert expected_frames(8, first=False, terminal=False, spec=SPEC) == 48


def test_first_chunk_adds_the_initial_history_stack():
    assert expected_frames(8, first=True, terminal=False, spec=SPEC) == 6 + 48


def test_terminal_last_step_contributes_no_frames():
    assert expected_frames(8, first=False, terminal=True, spec=SPEC) == 42
    assert expected_frames(1, first=False, terminal=True, spec=SPEC) == 0


def test_first_and_terminal_chunk():
    assert expected_frames(8, first=True, terminal=True, spec=SPEC) == 6 + 42
    assert expected_frames(1, first=True, terminal=True, spec=SPEC) == 6


def test_truncated_chunk_keeps_its_last_frames():
    # expected_frames takes no truncated flag: a truncated chunk has the layout of a middle one.
    msg = chunk(n_steps=5, truncated=True)
    assert msg.arrays["frames"].shape[0] == 30
    check_experience(msg, SPEC)
    assert reason(chunk(n_steps=5, truncated=True, n_frames=24)) == "bad_shape"


def test_frames_per_step_smaller_than_history():
    spec = ObsSpec(height=6, width=8, history=6, frames_per_step=4, n_actions=3)
    assert expected_frames(3, first=True, terminal=False, spec=spec) == 6 + 12
    assert expected_frames(3, first=True, terminal=True, spec=spec) == 6 + 8
    assert expected_frames(3, first=False, terminal=False, spec=spec) == 12


# --------------------------------------------------------------------------------------------
# check_experience: accepted chunks
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("first", [False, True])
@pytest.mark.parametrize("end", ["none", "terminal", "truncated"])
@pytest.mark.parametrize("n_steps", [1, 8])
def test_well_formed_chunks_pass(first, end, n_steps):
    check_experience(chunk(n_steps, first, end == "terminal", end == "truncated"), SPEC)


def test_decoded_chunk_passes():
    msg = chunk(4, first=True)
    decoded = decode(encode("experience", msg.meta, msg.arrays))
    check_experience(decoded, SPEC)


def test_recurrent_chunk_passes():
    msg = chunk(3, spec=RSPEC, behaviour_logp=np.full(3, -0.5, np.float32),
                lstm_h=np.zeros((1, 4), np.float32), lstm_c=np.ones((1, 4), np.float32))
    check_experience(msg, RSPEC)


def test_boundary_actions_pass():
    check_experience(chunk(2, actions=np.array([0, SPEC.n_actions - 1], np.int32)), SPEC)


def test_n_steps_at_max_steps_passes():
    check_experience(chunk(4), SPEC, max_steps=4)


# --------------------------------------------------------------------------------------------
# check_experience: rejected chunks
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("hw", [(8, 6), (6, 9), (60, 80)])
def test_wrong_frame_shape_is_rejected(hw):
    assert reason(chunk(3, frame_hw=hw)) == "bad_shape"


@pytest.mark.parametrize("delta", [-1, 1, 6])
def test_wrong_frame_count_is_rejected(delta):
    n = expected_frames(3, True, False, SPEC)
    assert reason(chunk(3, first=True, n_frames=n + delta)) == "bad_shape"


def test_terminal_chunk_with_frames_of_its_last_step_is_rejected():
    assert reason(chunk(3, terminal=True, n_frames=18)) == "bad_shape"


def test_first_chunk_without_initial_stack_is_rejected():
    assert reason(chunk(3, first=True, n_frames=18)) == "bad_shape"


@pytest.mark.parametrize("bad", [-1, 7, 2**31 - 1, -(2**31)])
def test_out_of_range_action_is_rejected(bad):
    actions = np.array([0, bad, 1], np.int32)
    assert reason(chunk(3, actions=actions)) == "bad_value"


@pytest.mark.parametrize("name", ["rewards", "raw_rewards"])
@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_non_finite_rewards_are_rejected(name, value):
    r = np.zeros(3, np.float32)
    r[1] = value
    assert reason(chunk(3, **{name: r})) == "bad_value"


def test_terminal_and_truncated_together_are_rejected():
    assert reason(chunk(3, terminal=True, truncated=True)) == "bad_field"
    assert reason(chunk(3, first=True, terminal=True, truncated=True)) == "bad_field"


@pytest.mark.parametrize("n_steps", [0, 5])
def test_n_steps_outside_bounds_is_rejected(n_steps):
    assert reason(chunk(n_steps), max_steps=4) == "bad_field"


def test_non_finite_or_positive_behaviour_logp_is_rejected():
    assert reason(chunk(2, behaviour_logp=np.array([-1.0, np.nan], np.float32))) == "bad_value"
    assert reason(chunk(2, behaviour_logp=np.array([-1.0, 0.5], np.float32))) == "bad_value"


def test_lstm_state_of_wrong_shape_or_non_finite_is_rejected():
    assert reason(chunk(2, spec=RSPEC, lstm_h=np.zeros((1, 5), np.float32)), RSPEC) == "bad_shape"
    assert reason(chunk(2, spec=RSPEC, lstm_c=np.full((1, 4), np.inf, np.float32)), RSPEC) == "bad_value"
