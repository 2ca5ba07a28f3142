"""The cores a process may use: its affinity, capped by a container's CPU quota."""
import os

import pytest

from common.cores import available_cores


def test_the_affinity_bounds_the_cores(tmp_path):
    assert available_cores(str(tmp_path)) == len(os.sched_getaffinity(0))  # no quota files: affinity alone


def test_a_cgroup_v2_quota_caps_them_rounded_up(tmp_path):
    (tmp_path / "cpu.max").write_text("50000 100000\n")  # half a CPU
    assert available_cores(str(tmp_path)) == 1
    (tmp_path / "cpu.max").write_text("max 100000\n")  # no limit
    assert available_cores(str(tmp_path)) == len(os.sched_getaffinity(0))


def test_a_cgroup_v1_quota_caps_them_too(tmp_path):
    (tmp_path / "cpu").mkdir()
    (tmp_path / "cpu" / "cpu.cfs_quota_us").write_text("100000\n")
    (tmp_path / "cpu" / "cpu.cfs_period_us").write_text("100000\n")
    assert available_cores(str(tmp_path)) == 1
    (tmp_path / "cpu" / "cpu.cfs_quota_us").write_text("-1\n")
    assert available_cores(str(tmp_path)) == len(os.sched_getaffinity(0))


@pytest.mark.parametrize("pinned", [1, 2])
def test_a_child_pinned_to_fewer_cores_gets_that_many(tmp_path, pinned):
    """A child process pinned (sched_setaffinity) to `pinned` of this process's cores counts
    exactly those: the affinity really bounds what available_cores reports."""
    import subprocess
    import sys

    mine = sorted(os.sched_getaffinity(0))
    if len(mine) <= pinned:
        pytest.skip(f"this process may use {len(mine)} core(s): pinning to {pinned} would bound nothing; run on a "
                    f"machine (or under an affinity mask) of more than {pinned} cores")
    cores = set(mine[:pinned])
    code = (f"import os; os.sched_setaffinity(0, {cores!r}); from common.cores import available_cores; "
            f"print(len(os.sched_getaffinity(0)), available_cores({str(tmp_path)!r}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=os.path.dirname(os.path.dirname(os.path.dirname(__file__))))
    assert out.stdout.split() == [str(pinned), str(pinned)]  # the pin took, and was counted
