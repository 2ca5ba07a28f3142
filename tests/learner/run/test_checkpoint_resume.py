"""A learner resumed from its checkpoint carries on exactly: weights, optimizer, counters, schedule."""
import os

import numpy as np
import pytest
import torch

from common.checkpoint import CheckpointError
from common.config import Config
from learner.service import Learner
from protos.experience import ObsSpec

SPEC = ObsSpec(60, 80, 6, 6, 3)


def batch(seed):
    rng = np.random.default_rng(seed)
    return {"states": rng.integers(0, 255, (16, 6, 60, 80), dtype=np.uint8),
            "next_states": rng.integers(0, 255, (16, 6, 60, 80), dtype=np.uint8),
            "actions": rng.integers(0, 3, 16), "rewards": rng.standard_normal(16).astype(np.float32),
            "terminals": rng.random(16) < 0.2}


def make_cfg(tmp_path, normalize_input=False):
    cfg = Config()
    cfg.dqn.normalize_input = normalize_input
    cfg.dqn.lr = 1e-3
    cfg.dqn.target_update_period = 3
    cfg.run.run_root = str(tmp_path)
    return cfg


def tensors_equal(a, b):
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(tensors_equal(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(tensors_equal(x, y) for x, y in zip(a, b))
    if isinstance(a, torch.Tensor):
        return torch.equal(a, b)
    return a == b


@pytest.mark.parametrize("normalize_input", [False, True])
def test_resume_restores_weights_optimizer_counters_and_schedule(tmp_path, normalize_input):
    """With --dqn.normalize_input the input statistics are part of the weights resumed."""
    run_dir = str(tmp_path / "run")
    os.makedirs(run_dir)
    first = Learner(make_cfg(tmp_path, normalize_input), run_dir, SPEC, ["a", "b", "c"])
    for i in range(5):
        first.trainer.algo.update(batch(i), observations=12_000 + i)
    first.c.restore(dict(frames=80_000, observations=13_000, episodes=42, version=5))
    first.trainer.anneal_start_frames = 60_000
    first.explore.update()
    first.checkpoints.save()

    second = Learner(make_cfg(tmp_path, normalize_input), run_dir, SPEC, ["a", "b", "c"], resume=True)
    assert second.c == first.c
    assert any("norm" in k for k in second.trainer.algo.online.state_dict()) == normalize_input
    assert second.trainer.algo.updates == first.trainer.algo.updates == 5
    assert tensors_equal(second.trainer.algo.online.state_dict(), first.trainer.algo.online.state_dict())
    assert tensors_equal(second.trainer.algo.target.state_dict(), first.trainer.algo.target.state_dict())
    assert tensors_equal(second.trainer.algo.optimizer.state_dict(), first.trainer.algo.optimizer.state_dict())
    second.explore.update()
    assert second.explore.epsilon == first.explore.epsilon == pytest.approx(1.0 - 0.9 * 20_000 / 2_000_000)
    # The next update is the same update in both: same weights, same RMSProp statistics.
    b = batch(99)
    out1, out2 = first.trainer.algo.update(b, 13_000), second.trainer.algo.update(b, 13_000)
    assert out1 == out2
    assert tensors_equal(second.trainer.algo.online.state_dict(), first.trainer.algo.online.state_dict())


def test_resume_without_checkpoint_says_so(tmp_path):
    run_dir = str(tmp_path / "empty")
    os.makedirs(run_dir)
    with pytest.raises(CheckpointError, match="no checkpoint"):
        Learner(make_cfg(tmp_path), run_dir, SPEC, ["a", "b", "c"], resume=True)


def test_resume_with_a_network_that_does_not_fit_is_refused_clearly(tmp_path):
    run_dir = str(tmp_path / "run")
    os.makedirs(run_dir)
    Learner(make_cfg(tmp_path), run_dir, SPEC, ["a", "b", "c"]).checkpoints.save()
    other = ObsSpec(60, 80, 6, 6, 4)  # a scenario with four actions
    with pytest.raises(CheckpointError, match="resume without changing"):
        Learner(make_cfg(tmp_path), run_dir, other, ["a", "b", "c", "d"], resume=True)


def test_a_background_checkpoint_holds_the_state_of_the_moment_it_was_taken(tmp_path):
    """Training goes on while the writer thread saves: the file must not pick up later updates."""
    run_dir = str(tmp_path / "run")
    os.makedirs(run_dir)
    first = Learner(make_cfg(tmp_path), run_dir, SPEC, ["a", "b", "c"])
    for i in range(3):
        first.trainer.algo.update(batch(i), observations=12_000 + i)
    first.c.restore(dict(observations=13_000, version=3))
    taken = {k: v.clone() for k, v in first.trainer.algo.online.state_dict().items()}
    first.checkpoints.save(background=True)
    for i in range(3, 6):  # meanwhile, on the loop
        first.trainer.algo.update(batch(i), observations=13_000 + i)
    first.c.restore(dict(observations=14_000))
    first.run_state.writer.wait()
    assert first.run_state.writer.failures == 0
    second = Learner(make_cfg(tmp_path), run_dir, SPEC, ["a", "b", "c"], resume=True)
    assert second.c.observations == 13_000 and second.trainer.algo.updates == 3
    assert tensors_equal(second.trainer.algo.online.state_dict(), taken)


def test_a_failed_background_checkpoint_is_counted_and_training_goes_on(tmp_path):
    run_dir = str(tmp_path / "run")
    os.makedirs(run_dir)
    learner = Learner(make_cfg(tmp_path), run_dir, SPEC, ["a", "b", "c"])
    with open(learner.run_state.ckpt_dir, "w"):  # a file where the folder should be: every write fails
        pass
    learner.checkpoints.save(background=True)
    learner.run_state.writer.wait()
    os.unlink(learner.run_state.ckpt_dir)
    assert learner.run_state.writer.failures == 1
    learner.checkpoints.save(background=True)  # the next one works
    learner.run_state.writer.wait()
    assert learner.run_state.writer.failures == 1 and os.path.exists(os.path.join(learner.run_state.ckpt_dir, "latest.json"))
