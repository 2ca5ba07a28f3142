"""The learner's device (--run.device): every tensor of an update where it was asked for, a
checkpoint of one device resumed and served on another, batches prepared one ahead exactly
as they would be sampled when needed, the replay's frames kept as a tensor, and a clear
refusal of a device the host lacks.

On a host without CUDA the device path runs through the same code on the CPU (pinned memory
off); the cases that need a GPU are skipped there and say so."""
from __future__ import annotations

import logging
import os
import subprocess
import sys

import numpy as np
import pytest
import torch
from torch.utils._python_dispatch import TorchDispatchMode

from common.config import Config, ConfigError
from common.devices import resolve, to_host
from feeding import RECURRENT, Fed
from learner.algos.base import Progress
from learner.algos.dqn.device_replay import DeviceReplayMemory
from learner.algos.dqn.replay import ReplayMemory
from learner.algos.dqn.trainer import DQNTrainer
from protos import decode, encode
from protos.experience import ObsSpec

CUDA = torch.cuda.is_available()
needs_cuda = pytest.mark.skipif(not CUDA, reason="torch sees no CUDA device here: the GPU side is not exercised; run on "
                                                  "a host with an NVIDIA GPU and a CUDA build of torch")
DEVICES = ["cpu", pytest.param("cuda", marks=needs_cuda)]
SPEC = ObsSpec(60, 80, 2, 1, 3)  # history 2, one frame a step: small stacks
NET = {"arch": "mnih2013", "history": 2, "height": 60, "width": 80, "n_actions": 3}


def dqn(cfg: Config) -> DQNTrainer:
    """A DQN trainer on the device its settings ask for."""
    return DQNTrainer(cfg, NET, SPEC, resolve(cfg.run.device))


def dqn_cfg(device="cpu", **run) -> Config:
    cfg = Config()
    cfg.run.device = device
    cfg.dqn.learning_starts, cfg.dqn.replay_ratio, cfg.dqn.batch_size, cfg.dqn.n_step = 1, 0.0, 8, 3
    cfg.dqn.lr, cfg.dqn.replay_capacity = 1e-3, 500
    for k, v in run.items():
        section, key = k.split("__")
        setattr(getattr(cfg, section), key, v)
    return cfg


def experience(episode: int, seq: int, n: int, rng, first: bool):
    frames = rng.integers(0, 255, ((2 if first else 0) + n, 60, 80), dtype=np.uint8)
    meta = {"actor_id": "a", "episode_id": episode, "seq": seq, "first": first, "terminal": False,
            "truncated": False, "n_steps": n, "policy_version": 0, "chunk": episode * 100 + seq}
    rewards = rng.integers(-1, 2, n).astype(np.float32)
    return decode(encode("experience", meta, {"frames": frames, "actions": rng.integers(0, 3, n).astype(np.int32),
                                               "rewards": rewards, "raw_rewards": rewards}))


def fill(trainer_or_assembler, chunks: int = 12, seed: int = 5) -> None:
    """The same chunks, in the same order, for every memory that is filled with this seed."""
    rng = np.random.default_rng(seed)
    if isinstance(trainer_or_assembler, DQNTrainer):
        fed = Fed(lambda c: trainer_or_assembler.ingest(c, Progress(0, 0, 0)), SPEC)
    else:
        fed = Fed(trainer_or_assembler, SPEC)
    for i in range(chunks):
        fed.add(experience(1 + i // 4, i % 4, 8, rng, first=i % 4 == 0))


def batches_seen(trainer: DQNTrainer) -> list:
    """Every batch the trainer's updates take, as host arrays, in order (a spy on its update)."""
    seen, step = [], trainer.algo.step

    def spy(batch, observations):
        seen.append({k: v.detach().cpu().numpy().copy() for k, v in batch.items()})
        return step(batch, observations)

    trainer.algo.step = spy
    return seen


class Devices(TorchDispatchMode):
    """The devices of every tensor each aten op reads or writes, but the copies between devices,
    0-dimensional tensors (a CPU scalar is allowed beside CUDA tensors; the optimizer's step
    counts live there) and the pinned host buffers batches go through."""

    CROSSING = ("aten._to_copy", "aten.copy_", "aten._copy_from", "aten.lift_fresh", "aten.detach")

    def __init__(self):
        super().__init__()
        self.seen, self.ops = set(), 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        out = func(*args, **(kwargs or {}))
        name = str(func.overloadpacket)
        if not name.startswith(self.CROSSING):
            self.ops += 1
            for x in torch.utils._pytree.tree_leaves((args, kwargs, out)):
                if isinstance(x, torch.Tensor) and x.dim() > 0 and not (CUDA and x.is_pinned()):
                    self.seen.add((x.device.type, name))
        return out


@pytest.mark.parametrize("device", DEVICES)
def test_every_tensor_of_a_dqn_update_is_on_the_learners_device(device):
    trainer = dqn(dqn_cfg(device, run__prefetch="on"))
    fill(trainer)
    assert trainer.train(Progress(96, 96, 0))  # the first batch: sampled now, the next one prepared
    with Devices() as mode:
        assert trainer.train(Progress(96, 96, 0))
    assert mode.ops > 50
    assert {d for d, _ in mode.seen} == {device}, sorted(mode.seen)
    state = trainer.state_dict()
    for key in ("online", "target"):
        assert all(t.device.type == device for t in state[key].values())
    assert all(t.device.type == device for s in state["optimizer"]["state"].values() for k, t in s.items() if k != "step")
    bytes_moved = trainer.metrics()["device/host_to_device_mb"]
    assert bytes_moved > 0 if device == "cuda" else bytes_moved == 0


@pytest.mark.parametrize("device", DEVICES)
def test_every_tensor_of_an_a3c_update_is_on_the_learners_device(device):
    from learner.algos.a3c.rollouts import RolloutAssembler
    from learner.algos.a3c.trainer import A3C
    from learner.algos.a3c.config import A3CConfig
    from rollouts import NET as A3C_NET, learner_spec, random_rollouts

    a3c = A3C(A3CConfig(lstm_size=32, correction="vtrace", normalize_input=True), A3C_NET, budget=100,
              device=resolve(device))
    rollouts = random_rollouts(Fed(RolloutAssembler(learner_spec()), learner_spec(), RECURRENT), np.random.default_rng(2),
                               [(5, False), (2, True), (5, False)])
    with Devices() as mode:
        figures = a3c.step(rollouts, 0)
    assert mode.ops > 50
    assert {d for d, _ in mode.seen} == {device}, sorted(mode.seen)
    assert all(p.device.type == device for p in a3c.model.parameters())
    assert all(np.isfinite(float(v)) for v in figures.values())


@pytest.mark.parametrize("written, read", [("cpu", "cpu"), pytest.param("cuda", "cpu", marks=needs_cuda),
                                           pytest.param("cpu", "cuda", marks=needs_cuda)])
def test_a_checkpoint_written_on_one_device_resumes_and_serves_on_another(tmp_path, written, read):
    from learner.service import Learner
    from serving import from_checkpoint

    run_dir = str(tmp_path / "run")
    os.makedirs(run_dir)
    from learner.run.rundir import save_config

    cfg = dqn_cfg(written, run__run_root=str(tmp_path))
    save_config(run_dir, cfg)
    first = Learner(cfg, run_dir, SPEC, ["a", "b", "c"])
    fill(first.trainer)
    for _ in range(3):
        first.trainer.train(Progress(96, 96, 0))
    first.c.observations = 96
    path = first.checkpoints.save()
    saved = torch.load(path, weights_only=True)  # as the file holds them: no map_location
    devices = {t.device.type for t in torch.utils._pytree.tree_leaves(saved) if isinstance(t, torch.Tensor)}
    assert devices == {"cpu"}  # a GPU run's file loads where there is no GPU

    second = Learner(dqn_cfg(read, run__run_root=str(tmp_path)), run_dir, SPEC, ["a", "b", "c"], resume=True)
    assert second.trainer.updates == 3
    for (k, a), b in zip(first.trainer.model.state_dict().items(), second.trainer.model.state_dict().values()):
        assert b.device.type == read
        torch.testing.assert_close(a.cpu(), b.cpu(), rtol=0, atol=0, msg=k)
    server = from_checkpoint(path, os.path.join(run_dir, "config.json"), device=resolve(read).device)
    model, version = server.weights.current()
    assert next(model.parameters()).device.type == read
    step = server.acting.step(np.zeros((2, 2, 60, 80), np.uint8), epsilon=0.0)
    with torch.no_grad():
        want = first.trainer.model(torch.zeros((2, 2, 60, 80), dtype=torch.uint8, device=first.trainer.algo.device))
    np.testing.assert_allclose(step.outputs["q"], want.cpu().numpy(), rtol=1e-4, atol=1e-5)


def test_prefetching_gives_the_same_batches_in_the_same_order_and_resumes_where_sampling_would():
    """--run.prefetch on: each update takes the batch prepared during the one before; the
    sampler runs as often and in the same order, so a seeded replay gives the same batches
    and the same weights. A checkpoint taken with a batch prepared ahead holds the replay's
    random state from before it: the resumed trainer samples that batch again."""
    plain = dqn(dqn_cfg(run__prefetch="off"))
    ahead = dqn(dqn_cfg(run__prefetch="on"))
    assert not plain.batches.ahead and ahead.batches.ahead
    got = {}
    for name, trainer in (("plain", plain), ("ahead", ahead)):
        fill(trainer)
        got[name] = batches_seen(trainer)
        for _ in range(4):
            assert trainer.train(Progress(96, 96, 0))
    assert ahead.batches.pending
    assert len(got["plain"]) == len(got["ahead"]) == 4
    for b_plain, b_ahead in zip(got["plain"], got["ahead"]):
        assert b_plain.keys() == b_ahead.keys()
        assert all(np.array_equal(b_plain[k], b_ahead[k]) for k in b_plain)
    for a, b in zip(plain.model.state_dict().values(), ahead.model.state_dict().values()):
        assert torch.equal(a, b)

    resumed = dqn(dqn_cfg(run__prefetch="on"))
    resumed.load_state_dict(ahead.state_dict())
    resumed.restore_replay({k: np.array(v) for k, v in ahead.replay_arrays().items()})
    after = batches_seen(resumed)
    plain_next = batches_seen(plain)
    resumed.train(Progress(96, 96, 0))
    plain.train(Progress(96, 96, 0))
    assert all(np.array_equal(after[0][k], plain_next[0][k]) for k in after[0])


def test_prefetching_follows_the_device_unless_told():
    assert not dqn(dqn_cfg()).batches.ahead  # auto, on the CPU: off
    if CUDA:
        assert dqn(dqn_cfg("cuda")).batches.ahead


def test_the_replay_kept_as_a_tensor_samples_what_the_numpy_replay_samples():
    """--dqn.replay_device learner: the frame ring is a torch tensor on the learner's device
    (here the CPU, the same code as on a GPU). Filled alike, both memories sample the same
    batches, and a snapshot of either restores into the other."""
    from learner.algos.dqn.assembler import Assembler

    host = ReplayMemory(200, 2, (60, 80), 1, seed=4)
    dev = DeviceReplayMemory(200, 2, (60, 80), 1, seed=4, device=torch.device("cpu"))
    assert isinstance(dev.frames, torch.Tensor)
    for memory in (host, dev):
        fill(Assembler(memory, SPEC), chunks=40)  # 320 transitions in a ring of 200: it wrapped
    assert len(host) == len(dev) == 200
    for _ in range(3):
        a, b = host.sample(16, 3, 0.9), dev.sample(16, 3, 0.9)
        assert a.keys() == b.keys()
        for k in a:
            assert np.array_equal(a[k], b[k].numpy() if isinstance(b[k], torch.Tensor) else b[k]), k
    snap = {k: np.array(v) for k, v in dev.snapshot().items()}
    back = ReplayMemory(200, 2, (60, 80), 1, seed=9)
    back.restore(snap)
    again = DeviceReplayMemory(200, 2, (60, 80), 1, seed=9, device=torch.device("cpu"))
    again.restore({k: np.array(v) for k, v in host.snapshot().items()})
    back.rng, again.rng = np.random.default_rng(1), np.random.default_rng(1)
    a, b = back.sample(32), again.sample(32)
    assert all(np.array_equal(a[k], np.asarray(b[k])) for k in a)


def test_a_trainer_with_the_replay_on_the_learners_device_trains_as_the_host_one():
    host = dqn(dqn_cfg())
    dev = dqn(dqn_cfg(dqn__replay_device="learner"))
    assert isinstance(dev.replay, DeviceReplayMemory)
    for trainer in (host, dev):
        fill(trainer)
        for _ in range(3):
            trainer.train(Progress(96, 96, 0))
    for a, b in zip(host.model.state_dict().values(), dev.model.state_dict().values()):
        assert torch.equal(a, b)


def test_amp_on_the_cpu_leaves_the_update_in_exact_float32():
    plain = dqn(dqn_cfg())
    amp = dqn(dqn_cfg(run__amp=True))
    for trainer in (plain, amp):
        fill(trainer)
        trainer.train(Progress(96, 96, 0))
    assert plain.metrics()["losses/td_loss"] == amp.metrics()["losses/td_loss"]
    for a, b in zip(plain.model.state_dict().values(), amp.model.state_dict().values()):
        assert torch.equal(a, b)


def test_checkpoint_tensors_go_to_the_host():
    state = {"a": torch.ones(2), "b": [torch.zeros(1), (torch.ones(1), 3)], "c": {"d": torch.ones(1, requires_grad=True)}}
    host = to_host(state)
    assert host["b"][1][1] == 3 and isinstance(host["b"][1], tuple)
    assert all(t.device.type == "cpu" and not t.requires_grad for t in torch.utils._pytree.tree_leaves(host)
               if isinstance(t, torch.Tensor))
    assert host["a"].data_ptr() == state["a"].data_ptr()  # on the CPU already: not copied


def test_a_device_spec_that_names_no_device_is_refused():
    for bad in ("gpu", "cuda:", "cuda:x", "CUDA", "mps", "", "cuda:1234"):
        with pytest.raises(ConfigError, match="auto, cpu, cuda or cuda:N"):
            resolve(bad)


@pytest.mark.skipif(CUDA, reason="torch sees a CUDA device here: the refusal is for hosts without one; run with "
                                 "CUDA_VISIBLE_DEVICES= (empty) to hide it")
def test_cuda_on_a_host_without_it_is_refused_at_once_and_auto_falls_back_to_the_cpu(tmp_path, caplog):
    with pytest.raises(ConfigError, match="sees no CUDA device; use --run.device cpu"):
        resolve("cuda")
    with pytest.raises(ConfigError, match="sees no CUDA device"):
        resolve("cuda:1")
    assert resolve("auto").device == torch.device("cpu") and "sees no CUDA device" in resolve("auto").why
    root = tmp_path / "runs"
    proc = subprocess.run([sys.executable, "-m", "doomfleet", "train", "--run.device", "cuda", "--run.run_root",
                           str(root), "--service.port", "47990"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "--run.device cuda: this torch" in proc.stderr and "sees no CUDA device" in proc.stderr
    assert not root.exists()  # refused before a run directory was made, and before any actor started
    proc = subprocess.run([sys.executable, "-m", "doomfleet", "serve", str(tmp_path), "--device", "cuda"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "--device cuda: this torch" in proc.stderr, proc.stderr[-2000:]
    from learner.service import Learner

    run_dir = str(tmp_path / "run")
    os.makedirs(run_dir)
    with caplog.at_level(logging.INFO, logger="learner"):
        Learner(dqn_cfg("auto", run__run_root=str(tmp_path)), run_dir, SPEC, ["a", "b", "c"])
    assert any("learner on --run.device auto: the CPU" in r.getMessage() for r in caplog.records)
