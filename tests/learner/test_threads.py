"""The learner's torch threads: the cores it may use, less those of the actors beside it."""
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


@pytest.mark.parametrize("beside", [0, 1, 2, 64])
def test_auto_threads_leave_the_local_actors_their_cores(tmp_path, restore_threads, beside):
    cfg = Config()
    cfg.run.run_root = str(tmp_path)
    Learner(cfg, str(tmp_path / "run"), ObsSpec(60, 80, 6, 6, 3), ["a", "b", "c"], beside=beside)
    assert torch.get_num_threads() == max(1, available_cores() - beside)


def test_threads_asked_for_are_taken_as_they_are(tmp_path, restore_threads):
    cfg = Config()
    cfg.run.run_root, cfg.run.torch_threads = str(tmp_path), 3
    Learner(cfg, str(tmp_path / "run"), ObsSpec(60, 80, 6, 6, 3), ["a", "b", "c"], beside=2)
    assert torch.get_num_threads() == 3
