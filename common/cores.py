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


def in_container() -> bool:
    """Whether this process runs in a container: Docker's and Podman's marker files, the
    `container` variable (Podman, systemd-nspawn), a Kubernetes pod's service variables."""
    return (os.path.exists("/.dockerenv") or os.path.exists("/run/.containerenv") or bool(os.environ.get("container"))
            or "KUBERNETES_SERVICE_HOST" in os.environ)


def online_cores(path: str = "/sys/devices/system/cpu/online") -> list | None:
    """The machine's online CPUs ("0-3,6" -> [0, 1, 2, 3, 6]); None where it cannot say."""
    try:
        out = []
        for part in open(path).read().strip().split(","):
            lo, _, hi = part.partition("-")
            out += range(int(lo), int(hi or lo) + 1)
        return out
    except (OSError, ValueError):
        return None


def own_cores(cgroup_root: str = "/sys/fs/cgroup", container: bool | None = None, online: list | None = None) -> tuple:
    """(cores, why): the cores this process may pin its workers to, as its own, or None and why
    not. Two cases share the cores with other containers, where pinning round-robin from the
    mask's first core would put every container's workers on that same core (so the scheduler
    places them instead):
    - a CPU quota smaller than the affinity mask (a container given `--cpus 1`, or a
      Kubernetes CPU limit, over the node's every core);
    - a container whose mask is the machine's every online core (compose's default: no cpuset,
      no quota). A container given a cpuset (`--cpuset-cpus`, Kubernetes' static CPU manager)
      has a narrower mask, its own, and is pinned within it.
    container: whether this is a container (None: in_container()); online: the machine's
    online cores (None: online_cores())."""
    cores = _affinity()
    if cores is None:
        return None, "this platform has no CPU affinity"
    quota = _quota(cgroup_root)
    if quota is not None and quota < len(cores):
        return None, f"a CPU quota of {quota:g} over {len(cores)} cores: the cores are shared, not this process's own"
    if container is None:
        container = in_container()
    online = online_cores() if online is None else online
    if container and online is not None and set(online) <= set(cores):
        return None, (f"a container whose CPU mask is the machine's every core ({len(cores)}, no cpuset): they are "
                      "shared with its sibling containers, not this process's own (give it --cpuset-cpus to pin)")
    return cores, ""
