"""Keep the memory torch frees, for its next batch: glibc's malloc otherwise hands a freed
batch's pages back to the kernel (a freed block above its mmap threshold, or a free top of the
heap above its trim threshold), and the next update of the same shapes takes a page fault on
every 4 KiB page again. On this project's 2-core machine that was a quarter of an A3C update's
time (tests/bench/bench_update.py --heap). Raising both thresholds once at start-up keeps the
pages mapped; a process then holds its peak heap, which for a learner or actor is its working
set anyway. A no-op where the C library is not glibc."""
from __future__ import annotations

import ctypes
import ctypes.util

M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_THRESHOLD = -1, -2, -3  # glibc's <malloc.h>
MMAP_THRESHOLD = 32 << 20  # glibc's ceiling on 64-bit: larger blocks (a replay memory) are still mapped on their own
TRIM_THRESHOLD = 1 << 30  # a free top of the heap below this stays
TOP_PAD = 16 << 20  # grow the heap by this much at once


def keep_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds for this process; True when they were set."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return all(mallopt(param, value) == 1 for param, value in
               ((M_MMAP_THRESHOLD, MMAP_THRESHOLD), (M_TRIM_THRESHOLD, TRIM_THRESHOLD), (M_TOP_PAD, TOP_PAD)))
