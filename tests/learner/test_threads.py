"""The learner's torch threads: the cores it may use, less those of the actors beside it."""
import os

import pytest
import torch

from common.config import Config
from common.cores import available_cores
from learner.service import Learner
from protos.experience import ObsSpec


@pytest.fixture
def restore_threads():
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)


@pytest.fixture
def pin():
    """Pins this (the test's) thread to n of its cores, as a machine with n cores would be; the
    affinity it had is restored after the test."""
    before = os.sched_getaffinity(0)

    def to(n: int) -> None:
        if len(before) < n:
            pytest.skip(f"this process may use {len(before)} cores, fewer than the {n} this case needs: run on a "
                        f"machine (or under an affinity mask) of {n} cores or more")
        os.sched_setaffinity(0, sorted(before)[:n])
        if available_cores() < n:  # the premise, not the expectation: a CPU quota below n cores
            pytest.skip(f"a CPU quota leaves this process {available_cores()} cores, fewer than the {n} this case "
                        f"needs: run outside that cgroup's quota (or with one of {n} CPUs or more)")

    yield to
    os.sched_setaffinity(0, before)


# cores the learner may use, actor processes beside it -> its torch threads
# (the cores the actors leave, at least one)
TABLE = [(1, 0, 1), (1, 1, 1), (1, 64, 1),
         (2, 0, 2), (2, 1, 1), (2, 2, 1), (2, 64, 1),
         (4, 0, 4), (4, 1, 3), (4, 2, 2), (4, 3, 1), (4, 4, 1), (4, 64, 1)]


@pytest.mark.parametrize("cores,beside,threads", TABLE)
def test_auto_threads_leave_the_local_actors_their_cores(tmp_path, restore_threads, pin, cores, beside, threads):
    pin(cores)
    torch.set_num_threads(7)  # none of the expected counts: the learner must set it
    cfg = Config()
    cfg.run.run_root = str(tmp_path)
    Learner(cfg, str(tmp_path / "run"), ObsSpec(60, 80, 6, 6, 3), ["a", "b", "c"], beside=beside)
    assert torch.get_num_threads() == threads


def test_threads_asked_for_are_taken_as_they_are(tmp_path, restore_threads):
    cfg = Config()
    cfg.run.run_root, cfg.run.torch_threads = str(tmp_path), 3
    Learner(cfg, str(tmp_path / "run"), ObsSpec(60, 80, 6, 6, 3), ["a", "b", "c"], beside=2)
    assert torch.get_num_threads() == 3
