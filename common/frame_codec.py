"""Lossless codecs for blocks of uint8 frames, for the compressed replay memory
(`--dqn.replay_compress`) and its snapshots. Each packs a C-contiguous block into bytes and
unpacks bytes into exactly the block's size: unpacking never makes more than that (a block read
from a file may be damaged or hostile), and a block that does not unpack to it is refused with
a ValueError.

Measured on DeathMatch and `basic` frames of 60x80 (BENCHMARKS.md, "Replay at scale"): lz4
keeps 0.93-0.95 of the bytes, zlib at level 1 0.69-0.74; the frames carry about 5 bits of
information per pixel after the best simple prediction, so no lossless codec gets far below
0.6 of them.
"""
from __future__ import annotations

import zlib

import lz4.block
import numpy as np

# codec -> frames per block: zlib's ratio gains little from longer blocks, and a batch reads
# only the frames it needs; lz4 finds a few more repeats across 8 frames
BLOCK_FRAMES = {"lz4": 8, "zlib": 1}


def pack(codec: str, block: np.ndarray) -> bytes:
    data = np.ascontiguousarray(block)
    if codec == "lz4":
        return lz4.block.compress(data, store_size=False)
    if codec == "zlib":
        return zlib.compress(data, 1)
    raise ValueError(f"unknown frame codec {codec!r}; known: {', '.join(BLOCK_FRAMES)}")


def unpack(codec: str, packed: bytes, shape: tuple, trusted: bool = False) -> np.ndarray:
    """The block of `shape` (uint8) that `packed` holds; ValueError if it does not hold one.
    trusted: a block this process packed (or checked): zlib's faster call, whose output is not
    bounded before it is made."""
    size = int(np.prod(shape))
    try:
        if codec == "lz4":
            raw = lz4.block.decompress(packed, uncompressed_size=size)
        elif codec == "zlib" and trusted:
            raw = zlib.decompress(packed, bufsize=size)
        elif codec == "zlib":
            d = zlib.decompressobj()
            raw = d.decompress(packed, size)
            if d.unconsumed_tail or d.unused_data or not d.eof:
                raise ValueError("more data than one block, or a truncated one")
        else:
            raise ValueError(f"unknown frame codec {codec!r}")
    except (lz4.block.LZ4BlockError, zlib.error) as e:
        raise ValueError(f"a frame block that does not unpack ({e})") from None
    if len(raw) != size:
        raise ValueError(f"a frame block of {len(raw)} bytes, not {size}")
    return np.frombuffer(raw, np.uint8).reshape(shape)
