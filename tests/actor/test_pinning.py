"""Which cores the actor supervisor pins its workers to (--pin-cpus auto): the cores that are
this process's own. Under a CPU quota smaller than the affinity mask (containers given `--cpus 1`
over a node's every core) the cores are shared, and pinning from the mask's first core would put
every container's workers on that one core; there it does not pin. The cgroup files are real
files in a folder of the test's own, read as the supervisor reads /sys/fs/cgroup."""
import os

import pytest

from actor.supervisor import cpu_plan

MINE = sorted(os.sched_getaffinity(0))


def cgroup(tmp_path, name: str, cpu_max: str | None) -> str:
    root = tmp_path / name
    root.mkdir()
    if cpu_max is not None:
        (root / "cpu.max").write_text(cpu_max + "\n")
    return str(root)


def test_without_a_quota_workers_go_round_robin_over_the_mask(tmp_path):
    root = cgroup(tmp_path, "none", None)
    assert cpu_plan(2 * len(MINE), "auto", root) == MINE + MINE
    assert cpu_plan(3, "auto", cgroup(tmp_path, "max", "max 100000")) == [MINE[i % len(MINE)] for i in range(3)]


@pytest.mark.skipif(len(MINE) < 2, reason="this process may use 1 core: a quota below the mask needs a mask of 2 "
                                           "cores or more; run on a machine (or under an affinity mask) of 2 or more")
def test_containers_with_a_quota_over_the_whole_mask_do_not_all_pin_to_its_first_core(tmp_path):
    """Two containers, each `--cpus 1` over the same mask: each would have pinned its one worker
    to MINE[0], both sharing one core while the others idled."""
    plans = [cpu_plan(1, "auto", cgroup(tmp_path, f"c{i}", "100000 100000")) for i in range(2)]
    assert plans == [[None], [None]]
    assert cpu_plan(1, "auto", cgroup(tmp_path, "half", "50000 100000")) == [None]


def test_a_quota_that_covers_the_mask_keeps_the_pinning(tmp_path):
    root = cgroup(tmp_path, "all", f"{100000 * len(MINE)} 100000")
    assert cpu_plan(len(MINE), "auto", root) == MINE


def test_none_never_pins(tmp_path):
    assert cpu_plan(3, "none", cgroup(tmp_path, "none", None)) == [None, None, None]
