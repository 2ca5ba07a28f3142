"""The replay memory with its uint8 frame ring on a torch device (`--dqn.replay_device
learner`): on a GPU, a batch's stacks are one gather there, and only the indices (a few KB)
cross from the host; the transitions' small arrays (ids, actions, rewards, links) stay on the
host, where sampling and n-step links are computed as before. The ring here (`DeviceFrameRing`)
is learner/algos/dqn/frame_ring.py's behind its five frame methods, and the memory
(`DeviceReplayMemory`) is learner/algos/dqn/replay.py's with this ring; snapshots hold the same
numpy arrays, so a snapshot taken with the ring on a GPU restores on a host and the reverse.

On the CPU the ring is a torch tensor in host memory: the same code as on a GPU (for tests),
no faster than the numpy ring.
"""
from __future__ import annotations

import numpy as np
import torch

from learner.algos.dqn.frame_ring import FrameRing
from learner.algos.dqn.replay import Forward, ReplayMemory


class DeviceFrameRing(FrameRing):
    STREAMS = False  # a snapshot copies the ring to the host anyway

    def __init__(self, frame_capacity: int, frame_shape: tuple, device: torch.device):
        self.device = device
        super().__init__(frame_capacity, frame_shape)

    def _alloc(self, shape: tuple):
        return torch.zeros(shape, dtype=torch.uint8, device=self.device)

    def _there(self, a: np.ndarray) -> torch.Tensor:
        """A host array on the ring's device. To a GPU through pinned memory without blocking (a
        plain copy from pageable memory would wait for the update in flight); a message's
        read-only arrays are copied first."""
        t = torch.from_numpy(np.require(a, None, ["C_CONTIGUOUS", "WRITEABLE"]))
        return t.pin_memory().to(self.device, non_blocking=True) if self.device.type == "cuda" else t

    def _write(self, slots: np.ndarray, frames: np.ndarray) -> None:
        self.frames[self._there(slots)] = self._there(frames)

    def _read(self, slots: np.ndarray) -> torch.Tensor:
        return self.frames[self._there(slots)]

    def array(self, n: int) -> np.ndarray:
        """(On a GPU a host copy of the ring: a snapshot's writer copies it once more.)"""
        return self.frames[:n].cpu().numpy()

    def _load(self, frames: np.ndarray) -> None:
        self.frames[:len(frames)] = self._there(frames)


class DeviceReplayMemory(ReplayMemory):
    device = Forward("ring")

    def __init__(self, capacity: int, history: int, frame_shape: tuple, frames_per_step: int, seed: int = 0,
                 frame_capacity: int | None = None, device: torch.device = torch.device("cpu"), priorities=None):
        fc = frame_capacity or self.default_frame_capacity(capacity, history, frames_per_step)
        super().__init__(capacity, history, frame_shape, frames_per_step, seed, fc, priorities,
                         ring=DeviceFrameRing(fc, frame_shape, device))
