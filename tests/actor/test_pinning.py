"""Which cores the actor supervisor pins its workers to (--pin-cpus auto): the cores that are
this process's own. Under a CPU quota smaller than the affinity mask (containers given `--cpus 1`
over a node's every core), or in a container whose mask is the machine's every core (compose's
actors, with neither a quota nor a cpuset), the cores are shared, and pinning from the mask's
first core would put every container's workers on that one core; there it does not pin. The
cgroup files are real files in a folder of the test's own, read as the supervisor reads
/sys/fs/cgroup; whether this is a container and the machine's online cores are passed in, as
common/cores.py reads them otherwise (this machine may itself be a container)."""
import os

import pytest

from actor.supervisor import cpu_plan

MINE = sorted(os.sched_getaffinity(0))
HOST = {"container": False}  # a bare machine (or VM): the mask is this process's own


def cgroup(tmp_path, name: str, cpu_max: str | None) -> str:
    root = tmp_path / name
    root.mkdir()
    if cpu_max is not None:
        (root / "cpu.max").write_text(cpu_max + "\n")
    return str(root)


def test_without_a_quota_workers_go_round_robin_over_the_mask(tmp_path):
    root = cgroup(tmp_path, "none", None)
    assert cpu_plan(2 * len(MINE), "auto", root, **HOST) == MINE + MINE
    assert cpu_plan(3, "auto", cgroup(tmp_path, "max", "max 100000"), **HOST) == [MINE[i % len(MINE)] for i in range(3)]


@pytest.mark.skipif(len(MINE) < 2, reason="this process may use 1 core: a quota below the mask needs a mask of 2 "
                                           "cores or more; run on a machine (or under an affinity mask) of 2 or more")
def test_containers_with_a_quota_over_the_whole_mask_do_not_all_pin_to_its_first_core(tmp_path):
    """Two containers, each `--cpus 1` over the same mask: each would have pinned its one worker
    to MINE[0], both sharing one core while the others idled."""
    plans = [cpu_plan(1, "auto", cgroup(tmp_path, f"c{i}", "100000 100000"), **HOST) for i in range(2)]
    assert plans == [[None], [None]]
    assert cpu_plan(1, "auto", cgroup(tmp_path, "half", "50000 100000"), **HOST) == [None]


def test_a_quota_that_covers_the_mask_keeps_the_pinning(tmp_path):
    root = cgroup(tmp_path, "all", f"{100000 * len(MINE)} 100000")
    assert cpu_plan(len(MINE), "auto", root, **HOST) == MINE


def test_none_never_pins(tmp_path):
    assert cpu_plan(3, "none", cgroup(tmp_path, "none", None)) == [None, None, None]


def test_containers_over_the_machines_every_core_without_a_quota_do_not_pin(tmp_path):
    """compose's actors: no quota, no cpuset, so each container's mask is the machine's every
    core; pinning from its first would put every scaled actor container's games on that core."""
    root = cgroup(tmp_path, "none", None)
    plans = [cpu_plan(1, "auto", root, container=True, online=MINE) for _ in range(2)]
    assert plans == [[None], [None]]
    assert cpu_plan(2, "auto", root, container=True, online=list(range(max(MINE) + 8))) == \
        [MINE[0], MINE[1 % len(MINE)]]  # a cpuset narrower than the machine: its own cores, pinned within
    assert cpu_plan(2, "auto", root, container=False, online=MINE) == [MINE[0], MINE[1 % len(MINE)]]


def test_the_machines_online_cores_are_read_as_the_kernel_lists_them(tmp_path):
    from common.cores import online_cores

    (tmp_path / "online").write_text("0-3,6,8-9\n")
    assert online_cores(str(tmp_path / "online")) == [0, 1, 2, 3, 6, 8, 9]
    (tmp_path / "online").write_text("0\n")
    assert online_cores(str(tmp_path / "online")) == [0]
    assert online_cores(str(tmp_path / "missing")) is None
    assert online_cores("/sys/devices/system/cpu/online")  # this machine's
