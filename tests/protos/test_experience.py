"""The frame layout of experience chunks (the learner's gate checks chunks against it:
tests/learner/test_gate.py)."""
from __future__ import annotations

from protos.experience import ObsSpec, expected_frames

SPEC = ObsSpec(height=6, width=8, history=6, frames_per_step=6, n_actions=7)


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
    assert expected_frames(5, first=False, terminal=False, spec=SPEC) == 30


def test_frames_per_step_smaller_than_history():
    spec = ObsSpec(height=6, width=8, history=6, frames_per_step=4, n_actions=3)
    assert expected_frames(3, first=True, terminal=False, spec=spec) == 6 + 12
    assert expected_frames(3, first=True, terminal=True, spec=spec) == 6 + 8
    assert expected_frames(3, first=False, terminal=False, spec=spec) == 12
