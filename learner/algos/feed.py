"""Batches onto the learner's device, for every algorithm.

`ToDevice` turns a batch of numpy arrays into tensors on the device. On the CPU that is
`torch.from_numpy` (no copy: the CPU path is what it always was). On CUDA each array is copied
into a pinned host buffer kept for its key and shape (two sets alternate, so a buffer whose copy
may still be in flight is never written), then to the device without blocking, on a stream of
its own; the compute stream waits for those copies only when it reaches them.

`Prefetch` keeps one batch ahead: `take()` returns the batch `prepare()` made while the last
update ran on the device (sampled, and its copy started), and the next `prepare()` makes the
one after. The sampler is called the same number of times in the same order as without it, so a
seeded replay gives the same batches in the same order (a test checks); the one difference in a
live run is that batch k is sampled before update k-1's chunks were read, not after.
"""
from __future__ import annotations

from typing import Callable

import numpy as np
import torch

from common.metric_names import Metric

HOST_TO_DEVICE = Metric("device/host_to_device_mb", "MiB of batches copied from host memory to the learner's device so "
                        "far (0 on the CPU, where a batch is not copied; with --dqn.replay_device learner only a batch's "
                        "small arrays: the ring's own frame writes and the indices of its gathers are not counted)",
                        "counter", old=("charts/host_to_device_mb",))


class ToDevice:
    def __init__(self, device: torch.device):
        self.device = device
        self.cuda = device.type == "cuda"
        self.bytes = 0  # bytes copied host -> device so far (0 on the CPU)
        if self.cuda:
            self._stream = torch.cuda.Stream(device)
            self._stages: list[dict] = [{}, {}]
            self._events: list = [None, None]
            self._turn = 0

    def __call__(self, arrays: dict) -> dict:
        if not self.cuda:
            return {k: a if isinstance(a, torch.Tensor) else torch.from_numpy(np.ascontiguousarray(a))
                    for k, a in arrays.items()}
        return self._copy(arrays)

    def _copy(self, arrays: dict) -> dict:
        turn, self._turn = self._turn, self._turn ^ 1
        if self._events[turn] is not None:
            self._events[turn].synchronize()  # that set's last copies are done: its buffers are free
        stage, out, moved = self._stages[turn], {}, 0
        compute = torch.cuda.current_stream(self.device)
        with torch.cuda.stream(self._stream):
            for k, a in arrays.items():
                if isinstance(a, torch.Tensor) and a.device == self.device:
                    out[k] = a  # already there (a replay kept on the device)
                    continue
                src = a if isinstance(a, torch.Tensor) else torch.from_numpy(np.ascontiguousarray(a))
                buf = stage.get(k)
                if buf is None or buf.shape != src.shape or buf.dtype != src.dtype:
                    buf = stage[k] = torch.empty(src.shape, dtype=src.dtype, pin_memory=True)
                buf.copy_(src)
                out[k] = buf.to(self.device, non_blocking=True)
                moved += buf.numel() * buf.element_size()
            event = torch.cuda.Event()
            event.record(self._stream)
            self._events[turn] = event
        compute.wait_stream(self._stream)
        for t in out.values():
            t.record_stream(compute)  # the allocator must not reuse them before the compute stream is done
        self.bytes += moved
        return out


class Prefetch:
    def __init__(self, sample: Callable[[], dict], to_device: ToDevice, ahead: bool):
        self.sample, self.to_device, self.ahead = sample, to_device, ahead
        self._next: dict | None = None

    @property
    def pending(self) -> bool:
        return self._next is not None

    def take(self) -> dict:
        """The batch for this update: the one prepared ahead, or one made now."""
        batch, self._next = self._next, None
        return batch if batch is not None else self.to_device(self.sample())

    def prepare(self) -> None:
        """After an update was launched: sample the next batch and start its copy (ahead only)."""
        if self.ahead and self._next is None:
            self._next = self.to_device(self.sample())

    def drop(self) -> None:
        """Forget the batch prepared ahead (its transitions are sampled again next time)."""
        self._next = None
