"""Grayscale + block-average down-sampling and delta frames, checked against hand arithmetic."""
from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from common.preprocess import FramePreprocessor, delta_frame, grayscale_downsample


def _round_half_up(x: Fraction) -> int:
    assert x >= 0
    return int(x + Fraction(1, 2))  # floor(x + 1/2)


def _by_hand(screen: np.ndarray, f: int) -> np.ndarray:
    h, w, c = screen.shape
    out = np.zeros((h // f, w // f), dtype=np.int64)
    for i in range(h // f):
        for j in range(w // f):
            vals = [int(screen[i * f + a, j * f + b, ch]) for a in range(f) for b in range(f) for ch in range(c)]
            out[i, j] = _round_half_up(Fraction(sum(vals), len(vals)))
    return out


def _block(values):
    """A 2x2x3 block from 12 values."""
    return np.array(values, dtype=np.uint8).reshape(2, 2, 3)


def test_each_output_pixel_is_rounded_mean_of_its_block():
    # Four 2x2x3 blocks with known sums, laid out so a transposed or mis-strided pooling
    # would mix them up.
    b00 = _block([10] * 12)                      # mean 10
    b01 = _block([1] * 6 + [2] * 6)              # sum 18 = 1.5 * 12 -> half rounds up to 2
    b10 = _block([1] * 7 + [2] * 5)              # sum 17 -> 1.416.. -> 1
    b11 = _block([255] * 12)                     # 255, and the sum does not overflow uint8
    screen = np.zeros((4, 4, 3), np.uint8)
    screen[0:2, 0:2] = b00
    screen[0:2, 2:4] = b01
    screen[2:4, 0:2] = b10
    screen[2:4, 2:4] = b11
    out = grayscale_downsample(screen, 2)
    assert out.dtype == np.uint8
    assert out.shape == (2, 2)
    np.testing.assert_array_equal(out, [[10, 2], [1, 255]])
    np.testing.assert_array_equal(out, _by_hand(screen, 2))


def test_round_half_up_and_just_below_half():
    # sum 12k + 6 is exactly k + 0.5 -> k + 1; 12k + 5 -> k.
    for k in (0, 7, 100, 254):
        up = np.full(12, k, np.int64)
        up[:6] += 1
        assert grayscale_downsample(_block(up), 2)[0, 0] == k + 1
        down = np.full(12, k, np.int64)
        down[:5] += 1
        assert grayscale_downsample(_block(down), 2)[0, 0] == k


def test_channel_mean_uses_all_three_channels_equally():
    screen = np.zeros((2, 2, 3), np.uint8)
    screen[..., 0] = 240  # red only: mean 80
    assert grayscale_downsample(screen, 2)[0, 0] == 80
    screen = np.zeros((2, 2, 3), np.uint8)
    screen[..., 2] = 240  # blue only: same
    assert grayscale_downsample(screen, 2)[0, 0] == 80


def test_random_small_screen_matches_hand_computation():
    rng = np.random.default_rng(0)
    screen = rng.integers(0, 256, (4, 6, 3), dtype=np.uint8)
    np.testing.assert_array_equal(grayscale_downsample(screen, 2), _by_hand(screen, 2))
    screen = rng.integers(0, 256, (6, 9, 3), dtype=np.uint8)
    np.testing.assert_array_equal(grayscale_downsample(screen, 3), _by_hand(screen, 3))


def test_factor_one_is_the_rounded_channel_mean():
    screen = np.array([[[0, 0, 1], [0, 1, 1], [255, 255, 254]]], np.uint8)  # 1/3, 2/3, 254.67
    np.testing.assert_array_equal(grayscale_downsample(screen, 1), [[0, 1, 255]])


def test_thesis_resolution_becomes_60x80():
    rng = np.random.default_rng(1)
    screen = rng.integers(0, 256, (120, 160, 3), dtype=np.uint8)
    out = grayscale_downsample(screen, 2)
    assert out.shape == (60, 80) and out.dtype == np.uint8
    s = screen.reshape(60, 2, 80, 2, 3).astype(np.int64).sum(axis=(1, 3, 4))
    np.testing.assert_array_equal(out, (2 * s + 12) // 24)  # floor(s / 12 + 1/2)


def test_non_contiguous_screen_is_handled():
    rng = np.random.default_rng(2)
    screen = rng.integers(0, 256, (8, 4, 3), dtype=np.uint8).transpose(1, 0, 2)  # (4, 8, 3) view
    assert not screen.flags.c_contiguous
    np.testing.assert_array_equal(grayscale_downsample(screen, 2), _by_hand(np.ascontiguousarray(screen), 2))


@pytest.mark.parametrize("shape,factor", [((121, 160, 3), 2), ((120, 161, 3), 2), ((120, 160, 3), 7)])
def test_indivisible_size_is_an_error(shape, factor):
    with pytest.raises(ValueError, match="not divisible"):
        grayscale_downsample(np.zeros(shape, np.uint8), factor)


# --------------------------------------------------------------------------------------------
# delta frames
# --------------------------------------------------------------------------------------------

def test_unchanged_pixels_are_128():
    a = np.array([[0, 17, 255]], np.uint8)
    out = delta_frame(a, a)
    assert out.dtype == np.uint8
    np.testing.assert_array_equal(out, [[128, 128, 128]])


@pytest.mark.parametrize("current,previous,expected", [
    (10, 0, 133),    # +10 / 2 = 5
    (11, 0, 133),    # +5.5 -> 5 (toward minus infinity)
    (1, 0, 128),     # +0.5 -> 0
    (0, 10, 123),    # -5
    (0, 11, 122),    # -5.5 -> -6
    (0, 1, 127),     # -0.5 -> -1: negative differences round down, not toward zero
    (0, 3, 126),     # -1.5 -> -2
    (255, 0, 255),   # largest increase: 127 + 128
    (0, 255, 0),     # largest decrease: -128 + 128, no uint8 wrap-around
    (200, 100, 178),
    (100, 200, 78),
])
def test_delta_by_hand(current, previous, expected):
    out = delta_frame(np.array([current], np.uint8), np.array([previous], np.uint8))
    assert out.dtype == np.uint8
    assert int(out[0]) == expected


def test_delta_over_all_pairs_stays_in_range_and_is_monotone():
    cur, prev = np.meshgrid(np.arange(256, dtype=np.uint8), np.arange(256, dtype=np.uint8))
    d = delta_frame(cur, prev).astype(np.int64)
    np.testing.assert_array_equal(d, (cur.astype(np.int64) - prev) // 2 + 128)
    assert (np.diff(d, axis=1) >= 0).all()  # increasing in current


# --------------------------------------------------------------------------------------------
# FramePreprocessor
# --------------------------------------------------------------------------------------------

def _screens(n, seed=0):
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, (4, 6, 3), dtype=np.uint8) for _ in range(n)]


def test_without_delta_frames_it_is_grayscale_downsample():
    p = FramePreprocessor(downsample=2, delta_frames=False)
    for s in _screens(3):
        np.testing.assert_array_equal(p(s), grayscale_downsample(s, 2))


def test_first_delta_frame_of_an_episode_is_all_128():
    p = FramePreprocessor(downsample=2, delta_frames=True)
    s0, s1, s2 = _screens(3)
    first = p(s0)
    assert first.shape == (2, 3) and first.dtype == np.uint8
    assert (first == 128).all()
    g0, g1, g2 = (grayscale_downsample(s, 2) for s in (s0, s1, s2))
    np.testing.assert_array_equal(p(s1), delta_frame(g1, g0))
    np.testing.assert_array_equal(p(s2), delta_frame(g2, g1))


def test_reset_starts_a_new_episode():
    p = FramePreprocessor(downsample=2, delta_frames=True)
    s0, s1, s2 = _screens(3, seed=4)
    p(s0)
    p(s1)
    p.reset()
    assert (p(s2) == 128).all()
    np.testing.assert_array_equal(p(s0), delta_frame(grayscale_downsample(s0, 2), grayscale_downsample(s2, 2)))


def test_preprocessors_keep_separate_state():
    a = FramePreprocessor(downsample=2, delta_frames=True)
    b = FramePreprocessor(downsample=2, delta_frames=True)
    s0, s1 = _screens(2, seed=5)
    a(s0)
    assert (b(s1) == 128).all()


@pytest.mark.parametrize("factor", [1, 2, 4])
def test_planar_variant_equals_the_reference_on_batches(factor):
    from common.preprocess import grayscale_downsample_planar

    rng = np.random.default_rng(factor)
    rgb = rng.integers(0, 256, (5, 120, 160, 3), dtype=np.uint8)
    planar = np.ascontiguousarray(rgb.transpose(0, 3, 1, 2))
    want = np.stack([grayscale_downsample(x, factor) for x in rgb])
    assert np.array_equal(grayscale_downsample_planar(planar, factor), want)
    assert np.array_equal(grayscale_downsample_planar(planar[0], factor), want[0])


def test_planar_delta_frames_match_the_rgb_ones():
    rng = np.random.default_rng(7)
    rgb = rng.integers(0, 256, (4, 8, 8, 3), dtype=np.uint8)
    a, b = FramePreprocessor(2, True), FramePreprocessor(2, True, planar=True)
    assert np.array_equal(a(rgb[:2]), b(np.ascontiguousarray(rgb[:2].transpose(0, 3, 1, 2))))
    assert np.array_equal(a(rgb[2:]), b(np.ascontiguousarray(rgb[2:].transpose(0, 3, 1, 2))))
