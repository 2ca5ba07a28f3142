"""The thesis's frame preprocessing (section 5.2): grayscale by averaging the color channels,
down-sampling by block averaging, optional delta frames. Frames stay uint8."""
from __future__ import annotations

import numpy as np


def grayscale_downsample(screen: np.ndarray, factor: int) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> (H/f, W/f) uint8: the mean of the f*f*3 values, rounded half up."""
    h, w, c = screen.shape
    if h % factor or w % factor:
        raise ValueError(f"screen {w}x{h} is not divisible by downsample factor {factor}")
    n = factor * factor * c
    blocks = screen.reshape(h // factor, factor, w // factor, factor * c)
    total = blocks.sum(axis=(1, 3), dtype=np.uint32)
    return ((total + n // 2) // n).astype(np.uint8)


def delta_frame(current: np.ndarray, previous: np.ndarray) -> np.ndarray:
    """Difference to the previous frame, stored as uint8: (current - previous) / 2 + 128,
    rounded toward minus infinity, so 128 means "unchanged"."""
    d = (current.astype(np.int16) - previous.astype(np.int16)) // 2 + 128
    return d.astype(np.uint8)


class FramePreprocessor:
    """Turns raw ViZDoom screens into observation frames, keeping delta-frame state per episode."""

    def __init__(self, downsample: int, delta_frames: bool):
        self.downsample = downsample
        self.delta_frames = delta_frames
        self._previous = None

    def reset(self) -> None:
        self._previous = None

    def __call__(self, screen: np.ndarray) -> np.ndarray:
        frame = grayscale_downsample(screen, self.downsample)
        if not self.delta_frames:
            return frame
        previous = frame if self._previous is None else self._previous
        self._previous = frame
        return delta_frame(frame, previous)
