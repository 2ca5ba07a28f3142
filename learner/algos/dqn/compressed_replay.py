"""The replay memory with its frame ring compressed (`--dqn.replay_compress lz4|zlib`): frames
are kept in blocks of consecutive frame ids (8 for lz4, 1 for zlib), each packed by the codec
(common/frame_codec.py), and unpacked when a batch is built. BENCHMARKS.md ("Replay at scale")
has the ratios and costs measured on DeathMatch and `basic` frames.

The ring (`CompressedFrameRing`) keeps learner/algos/dqn/frame_ring.py's addressing exactly:
frame id i lives in slot i % frame_capacity (frame_capacity a multiple of the block), so which
transitions are valid is the same as uncompressed. The block being filled is kept raw
(`staging`) and packed when its last frame arrives; until then the slot's previous block (a lap
older) still holds that block's older frames, which are still valid by the ring's rule, and
reads take each frame from where it is. The memory (`CompressedReplayMemory`) is
learner/algos/dqn/replay.py's with this ring.

A packed block is an immutable bytes object: a snapshot holds the list of them (a copy of
references, not of frames), written to the file block by block (common/checkpoint.py) while
training replaces blocks.
"""
from __future__ import annotations

import numpy as np

from common.frame_codec import BLOCK_FRAMES, pack, unpack
from common.replay_format import PACKED, Blocks, check_blocks, packed_blocks
from learner.algos.dqn.frame_ring import FrameRing
from learner.algos.dqn.replay import Forward, ReplayMemory


class CompressedFrameRing(FrameRing):
    STREAMS = False  # its snapshot's blocks are immutable bytes already

    def __init__(self, frame_capacity: int, frame_shape: tuple, codec: str, block: int):
        """frame_capacity: a multiple of block."""
        self.codec, self.block = codec, block
        super().__init__(frame_capacity, frame_shape)

    # -- the five frame methods of FrameRing ------------------------------------------------
    def _alloc(self, shape: tuple):
        n, *frame = shape
        self.block_shape = (self.block, *frame)
        self.blocks: list = [None] * (n // self.block)  # packed blocks by ring slot; None: never written
        self.staging = np.zeros(self.block_shape, np.uint8)  # the block being filled, raw
        self.packed_bytes = 0  # the packed blocks' sizes, summed
        return np.zeros((0, *frame), np.uint8)  # self.frames: only its frame shape is used

    def _write(self, slots: np.ndarray, frames: np.ndarray) -> None:
        """slots are consecutive (FrameRing.add writes at the cursor, in order)."""
        b = self.block
        for slot, frame in zip(slots.tolist(), frames):
            at = slot % b
            self.staging[at] = frame
            if at == b - 1:
                self.store(slot // b, pack(self.codec, self.staging))

    def store(self, i: int, packed) -> None:
        """Block slot i holds `packed` now (None: nothing), its bytes counted."""
        old = self.blocks[i]
        self.packed_bytes += (0 if packed is None else len(packed)) - (0 if old is None else len(old))
        self.blocks[i] = packed

    def _read(self, slots: np.ndarray) -> np.ndarray:
        b = self.block
        flat = np.asarray(slots).reshape(-1)
        block, at = flat // b, flat % b
        nid = self.next_frame_id
        staged = (block == (nid // b) % len(self.blocks)) & (at < nid % b)
        out = np.empty((len(flat), *self.block_shape[1:]), np.uint8)
        if staged.any():
            out[staged] = self.staging[at[staged]]
        rest = ~staged
        wanted, which = np.unique(block[rest], return_inverse=True)
        unpacked = np.zeros((len(wanted), *self.block_shape), np.uint8)
        for j, i in enumerate(wanted.tolist()):
            if self.blocks[i] is not None:
                unpacked[j] = unpack(self.codec, self.blocks[i], self.block_shape, trusted=True)
        out[rest] = unpacked[which, at[rest]]
        return out.reshape(*np.shape(slots), *self.block_shape[1:])

    def array(self, n: int) -> np.ndarray:
        """The ring's first n frames, unpacked (for tests and small memories: snapshots keep the
        packed blocks)."""
        return self._read(np.arange(n))

    def _load(self, frames) -> None:
        """Raw frames 0..len-1 of the ring, packed here; or (blocks, staging) as they were."""
        self.blocks = [None] * len(self.blocks)
        self.packed_bytes = 0
        if isinstance(frames, tuple):
            blocks, staging = frames
            for i, packed in enumerate(blocks):
                self.store(i, packed)
            self.staging = staging.copy()
            return
        b = self.block
        whole = len(frames) // b * b
        for i in range(whole // b):
            self.store(i, pack(self.codec, frames[i * b:(i + 1) * b]))
        self.staging[:len(frames) - whole] = frames[whole:]

    def nbytes(self) -> int:
        """Memory the frames take: the packed blocks and the staging block."""
        return self.packed_bytes + self.staging.nbytes

    # -- snapshots ----------------------------------------------------------------------------
    def snapshot_arrays(self, used: int) -> dict:
        """Packed as the ring holds them (references to its blocks), and the staging block."""
        blocks = self.blocks[:-(-used // self.block)]
        return {"frame_codec": np.frombuffer(self.codec.encode("ascii"), np.uint8).copy(),
                "frame_block_sizes": np.array([0 if p is None else len(p) for p in blocks], np.int64),
                "frame_blocks": Blocks(p for p in blocks if p is not None),
                "frame_staging": self.staging.copy()}

    def checked(self, snap: dict, used: int):
        if not all(k in snap for k in PACKED):
            return super().checked(snap, used)  # raw frames (or another layout): packed here
        codec, blocks, staging = packed_blocks(snap, self.block_shape[1:])
        if (codec, staging.shape[0]) != (self.codec, self.block):
            return super().checked(snap, used)
        if len(blocks) != -(-used // self.block):
            raise ValueError(f"{len(blocks)} packed blocks for {used} frames")
        check_blocks(codec, blocks, self.block_shape)  # kept packed: each unpacked here once, to check it
        return blocks, staging

    def load(self, frames, next_frame_id: int) -> None:
        super().load(frames, next_frame_id)
        if not isinstance(frames, tuple) and next_frame_id > self.frame_capacity:
            # wrapped, packed here from raw frames: the block being filled is its slot's (a lap's mix)
            current = self.blocks[(next_frame_id // self.block) % len(self.blocks)]
            if current is not None:
                self.staging = unpack(self.codec, current, self.block_shape).copy()


class CompressedReplayMemory(ReplayMemory):
    codec = Forward("ring")
    block = Forward("ring")  # frames a packed block
    blocks = Forward("ring")  # the packed blocks by ring slot

    def __init__(self, capacity: int, history: int, frame_shape: tuple, frames_per_step: int, seed: int = 0,
                 frame_capacity: int | None = None, priorities=None, codec: str = "zlib", block: int | None = None):
        block = block or BLOCK_FRAMES[codec]
        fc = frame_capacity or self.default_frame_capacity(capacity, history, frames_per_step)
        fc = -(-fc // block) * block
        super().__init__(capacity, history, frame_shape, frames_per_step, seed, fc, priorities,
                         ring=CompressedFrameRing(fc, frame_shape, codec, block))
