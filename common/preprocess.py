"""The thesis's frame preprocessing (section 5.2): grayscale by averaging the color channels,
down-sampling by block averaging, optional delta frames. Frames stay uint8.

Functions take one screen (H, W, 3) or a batch (N, H, W, 3): the actor preprocesses all the
frames of an agent step in one call, which is several times cheaper per frame than one call
per frame (numpy's per-call cost dominates at 160x120).
"""
from __future__ import annotations

import functools

import numpy as np


@functools.lru_cache(maxsize=None)
def _rounding_table(n: int) -> np.ndarray:
    """table[s] = round-half-up(s / n) for every possible block sum s."""
    return ((np.arange(255 * n + 1, dtype=np.uint32) + n // 2) // n).astype(np.uint8)


def grayscale_downsample(screen: np.ndarray, factor: int) -> np.ndarray:
    """(..., H, W, 3) uint8 RGB -> (..., H/f, W/f) uint8: the mean of each f*f*3 block of
    values, rounded half up."""
    *lead, h, w, c = screen.shape
    if h % factor or w % factor:
        raise ValueError(f"screen {w}x{h} is not divisible by downsample factor {factor}")
    if 255 * factor * factor * c > 65535:  # block sums are uint16
        raise ValueError(f"downsample factor {factor} is too large")
    x = screen.reshape(-1, h // factor, factor, w * c)
    rows = x[:, :, 0].astype(np.uint16) if factor == 1 else np.add(x[:, :, 0], x[:, :, 1], dtype=np.uint16)
    for i in range(2, factor):  # the block's rows
        rows = rows + x[:, :, i]
    cols = rows.reshape(-1, h // factor, w // factor, factor * c)
    total = cols[..., 0] + cols[..., 1]
    for i in range(2, factor * c):  # then its columns and channels (chained adds beat .sum here)
        total = total + cols[..., i]
    return _rounding_table(factor * factor * c)[total].reshape(*lead, h // factor, w // factor)


def grayscale_downsample_planar(screen: np.ndarray, factor: int) -> np.ndarray:
    """The same as grayscale_downsample for channel-first screens, (..., 3, H, W) uint8, as
    ViZDoom renders them in its CRCGCB format; the actor's fast path (contiguous planes make
    the sums cheaper)."""
    *lead, c, h, w = screen.shape
    if h % factor or w % factor:
        raise ValueError(f"screen {w}x{h} is not divisible by downsample factor {factor}")
    if 255 * factor * factor * c > 65535:
        raise ValueError(f"downsample factor {factor} is too large")
    x = screen.reshape(-1, c, h, w)
    total = x[:, 0].astype(np.uint16) if c == 1 else np.add(x[:, 0], x[:, 1], dtype=np.uint16)
    for i in range(2, c):  # channels
        total += x[:, i]
    rows = total.reshape(-1, h // factor, factor, w)
    total = rows[:, :, 0]
    for i in range(1, factor):  # rows of a block
        total = total + rows[:, :, i]
    cols = total.reshape(-1, h // factor, w // factor, factor)
    total = cols[..., 0]
    for i in range(1, factor):  # columns of a block
        total = total + cols[..., i]
    return _rounding_table(factor * factor * c)[total].reshape(*lead, h // factor, w // factor)


def delta_frame(current: np.ndarray, previous: np.ndarray) -> np.ndarray:
    """Difference to the previous frame, stored as uint8: (current - previous) / 2 + 128,
    rounded toward minus infinity, so 128 means "unchanged"."""
    d = (current.astype(np.int16) - previous.astype(np.int16)) // 2 + 128
    return d.astype(np.uint8)


class FramePreprocessor:
    """Turns raw ViZDoom screens into observation frames, keeping delta-frame state per episode.
    Screens are (H, W, 3) RGB, or channel-first with `planar` (ViZDoom's CRCGCB), or one gray
    channel (H, W) with `gray` (ViZDoom's GRAY8)."""

    def __init__(self, downsample: int, delta_frames: bool, planar: bool = False, gray: bool = False):
        self.downsample = downsample
        self.delta_frames = delta_frames
        if gray:  # already one channel, (..., H, W): only the block average is left
            self._gray = lambda x, f: grayscale_downsample_planar(x[..., None, :, :], f)
        else:
            self._gray = grayscale_downsample_planar if planar else grayscale_downsample
        self._previous = None

    def reset(self) -> None:
        self._previous = None

    def __call__(self, screens: np.ndarray) -> np.ndarray:
        """One screen -> (h, w), or N consecutive screens -> (N, h, w)."""
        frames = self._gray(screens, self.downsample)
        if not self.delta_frames:
            return frames
        batch = frames.reshape(-1, *frames.shape[-2:])
        first = batch[:1] if self._previous is None else self._previous[None]
        previous = np.concatenate([first, batch[:-1]])
        self._previous = batch[-1].copy()
        return delta_frame(batch, previous).reshape(frames.shape)
