"""Linear schedules for epsilon and the learning rate."""
from __future__ import annotations

import pytest

from common.schedules import linear


def test_starts_at_start():
    assert linear(1.0, 0.1, 2_000_000, 0) == 1.0


def test_ends_at_end():
    assert linear(1.0, 0.1, 2_000_000, 2_000_000) == pytest.approx(0.1)


def test_midpoint_is_halfway():
    assert linear(1.0, 0.1, 2_000_000, 1_000_000) == pytest.approx(0.55)
    assert linear(0.0, 10.0, 4.0, 1.0) == pytest.approx(2.5)


def test_holds_before_and_after():
    assert linear(1.0, 0.1, 100, -5) == 1.0
    assert linear(1.0, 0.1, 100, 10_000) == pytest.approx(0.1)


def test_increasing_schedule():
    assert linear(0.0, 1.0, 10, 5) == pytest.approx(0.5)
    assert linear(0.0, 1.0, 10, 20) == 1.0


def test_learning_rate_decays_to_zero():
    assert linear(2e-5, 0.0, 1_000_000, 250_000) == pytest.approx(1.5e-5)
    assert linear(2e-5, 0.0, 1_000_000, 1_000_000) == 0.0


def test_zero_duration_jumps_to_end():
    assert linear(1.0, 0.1, 0, 0) == 0.1
    assert linear(1.0, 0.1, 0, 5) == 0.1
    assert linear(1.0, 0.1, 0, -1) == 1.0
