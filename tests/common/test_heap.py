"""The learner's malloc thresholds (common/heap.py): the float copies an update makes and frees
are reused without page faults. Each case runs in a fresh process, since mallopt is
process-wide. (glibc's own thresholds adapt as a process runs, so how often its defaults fault
varies from run to run: 0 to 10,000 faults a round here; only the kept heap is held to a bound.)"""
import platform
import subprocess
import sys

import pytest

WORKLOAD = """
import resource, sys, torch
from common.heap import keep_freed_memory
from common.networks import InputNorm
torch.set_num_threads(1)
print(keep_freed_memory() if sys.argv[1] == "kept" else "default")
norm, x = InputNorm((4, 60, 80)), torch.randint(0, 255, (136, 4, 60, 80), dtype=torch.uint8)
for _ in range(5):  # warm-up: the heap grows to the working set once
    norm.observe(x); norm(x)
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(20):  # an A3C batch's input statistics and scaling: 10 MB float copies, made and freed
    norm.observe(x); norm(x)
print((resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / 20)
"""
PAGES = 136 * 4 * 60 * 80 * 4 // 4096  # one float copy of the batch


def faults_per_round(mode: str) -> tuple:
    out = subprocess.run([sys.executable, "-c", WORKLOAD, mode], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    applied, faults = out.stdout.split()[-2:]
    return applied, float(faults)


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc",
                    reason="not glibc: the thresholds under test are glibc malloc's (mallopt), and this C library's "
                           "allocator stays as it is; run on a glibc system (Debian, Ubuntu, Fedora)")
def test_kept_heap_reuses_an_updates_freed_batches_without_page_faults():
    runs = [faults_per_round("kept") for _ in range(2)]
    assert all(applied == "True" for applied, _ in runs), "mallopt refused the thresholds"
    kept = min(faults for _, faults in runs)
    assert kept < PAGES / 4, f"{kept:.0f} page faults a round with the heap kept ({PAGES} pages a copy)"
