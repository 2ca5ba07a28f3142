"""How many cores this process may really use: its CPU affinity, and the container's CPU quota
(cgroup v2 `cpu.max`, v1 `cpu.cfs_quota_us`) where one is set. torch's own default counts the
machine's cores, so in a container limited to 2 CPUs of a 64-core host it starts 32 threads
that take turns on 2 cores."""
from __future__ import annotations

import math
import os


def _quota(root: str) -> float | None:
    try:  # cgroup v2: "max 100000" or "200000 100000"
        quota, period = open(os.path.join(root, "cpu.max")).read().split()[:2]
        return None if quota == "max" else int(quota) / int(period)
    except (OSError, ValueError):
        pass
    try:  # cgroup v1
        quota = int(open(os.path.join(root, "cpu", "cpu.cfs_quota_us")).read())
        period = int(open(os.path.join(root, "cpu", "cpu.cfs_period_us")).read())
        return None if quota <= 0 else quota / period
    except (OSError, ValueError):
        return None


def _affinity() -> list | None:
    """The cores this process may run on, sorted; None where the platform cannot say."""
    try:
        return sorted(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return None


def available_cores(cgroup_root: str = "/sys/fs/cgroup") -> int:
    """The cores this process may run on, at most the CPU quota (rounded up), at least 1."""
    mask = _affinity()
    cores = len(mask) if mask is not None else os.cpu_count() or 1
    quota = _quota(cgroup_root)
    if quota is not None:
        cores = min(cores, math.ceil(quota))
    return max(1, cores)


def own_cores(cgroup_root: str = "/sys/fs/cgroup") -> tuple:
    """(cores, why): the cores this process may pin its workers to, as its own, or None and why
    not. Under a CPU quota smaller than its affinity mask (a container given `--cpus 1`, or a
    Kubernetes CPU limit, over the node's every core) the mask is shared with the node's other
    containers: pinning round-robin from its first core would put every such container's
    workers on that same core, so the scheduler places them instead."""
    cores = _affinity()
    if cores is None:
        return None, "this platform has no CPU affinity"
    quota = _quota(cgroup_root)
    if quota is not None and quota < len(cores):
        return None, f"a CPU quota of {quota:g} over {len(cores)} cores: the cores are shared, not this process's own"
    return cores, ""
