"""`doomfleet serve RUN` as compose runs it beside a learner: started before the run has a
checkpoint, it waits (no exit, no restart loop), serves the first checkpoint once it lands,
then each newer one; a damaged or mismatched checkpoint is refused and the served weights stay."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from common import checkpoint
from common.config import Config, EnvConfig
from common.networks import build_network
from conftest import text_of, wait_until
from doomfleet_client import PolicyClient

pytestmark = pytest.mark.slow

ENV = EnvConfig(scenario="basic", max_episode_frames=0, frame_skip=4)
NET = {"arch": "mnih2013", "head": "q", "history": 6, "height": 60, "width": 80, "n_actions": 3}


def write_checkpoint(run, name: str, version: int, seed: int, net: dict = NET):
    """A learner's checkpoint as the learner writes it (common.checkpoint.save: the file, then
    latest.json naming it), of a network initialized from `seed`."""
    torch.manual_seed(seed)
    model = build_network(net)
    checkpoint.save(str(run / "checkpoints"), name, {"algo": {"online": model.state_dict()}, "algo_name": "dqn",
                                                     "net": net, "policy_key": "online",
                                                     "counters": {"version": version}})
    return model


def q_of(model, obs):
    with torch.no_grad():
        return model(torch.from_numpy(obs))[:, :].numpy()


def test_serve_waits_for_a_runs_first_checkpoint_then_follows_the_newest(tmp_path, base_port):
    run = tmp_path / "runs" / "main"  # not there yet: the learner makes it
    log = tmp_path / "serve.log"
    with open(log, "w") as fh:
        p = subprocess.Popen([sys.executable, "-m", "doomfleet.cli", "serve", str(run), "--port", str(base_port),
                              "--follow-s", "0.5"], stdout=fh, stderr=subprocess.STDOUT)
    addr = f"tcp://127.0.0.1:{base_port}"
    obs = np.random.default_rng(0).integers(0, 255, (4, 6, 60, 80), dtype=np.uint8)
    try:
        wait_until(lambda: "waiting for the first checkpoint" in text_of(log), 60, "serve to say what it waits for",
                   every=0.2)
        run.mkdir(parents=True)
        cfg = Config()
        cfg.env = ENV
        (run / "config.json").write_text(json.dumps(cfg.to_dict()))
        assert p.poll() is None, text_of(log)  # waiting, not failed: nothing for a restart policy to loop on
        first = write_checkpoint(run, "ckpt_0001.pt", version=3, seed=1)
        wait_until(lambda: "serving dqn policy v3" in text_of(log), 60, lambda: f"the first checkpoint served:\n{text_of(log)}")
        with PolicyClient(addr) as c:
            assert c.info()["version"] == 3
            np.testing.assert_allclose([r["q"] for r in c.act_batch(obs)], q_of(first, obs), rtol=1e-5, atol=1e-6)
            newer = write_checkpoint(run, "ckpt_0002.pt", version=9, seed=2)
            wait_until(lambda: c.info()["version"] == 9, 30, lambda: f"v9 served:\n{text_of(log)}")
            np.testing.assert_allclose([r["q"] for r in c.act_batch(obs)], q_of(newer, obs), rtol=1e-5, atol=1e-6)

            # a checkpoint of another network: refused, named, v9 stays
            write_checkpoint(run, "ckpt_0003.pt", version=11, seed=3, net=dict(NET, n_actions=5))
            wait_until(lambda: "not serving" in text_of(log) and "ckpt_0003.pt" in text_of(log), 30,
                       lambda: f"the other network refused:\n{text_of(log)}")
            # a damaged file behind a manifest that names it: refused too
            write_checkpoint(run, "ckpt_0004.pt", version=12, seed=4)
            with open(run / "checkpoints" / "ckpt_0004.pt", "r+b") as fh:
                fh.seek(100)
                fh.write(b"\xff" * 64)
            wait_until(lambda: "ckpt_0004.pt" in text_of(log), 30, lambda: f"the damaged file refused:\n{text_of(log)}")
            assert c.info()["version"] == 9
            np.testing.assert_allclose([r["q"] for r in c.act_batch(obs)], q_of(newer, obs), rtol=1e-5, atol=1e-6)
            last = write_checkpoint(run, "ckpt_0005.pt", version=13, seed=5)
            wait_until(lambda: c.info()["version"] == 13, 30, lambda: f"v13 served:\n{text_of(log)}")
            np.testing.assert_allclose([r["q"] for r in c.act_batch(obs)], q_of(last, obs), rtol=1e-5, atol=1e-6)
        assert p.poll() is None, text_of(log)
    finally:
        p.terminate()
        p.wait(30)
    assert p.returncode == 0, text_of(log)


def test_serve_stopped_while_it_waits_exits_cleanly(tmp_path, base_port):
    log = tmp_path / "serve.log"
    with open(log, "w") as fh:
        p = subprocess.Popen([sys.executable, "-m", "doomfleet.cli", "serve", str(tmp_path / "nothing"), "--port",
                              str(base_port)], stdout=fh, stderr=subprocess.STDOUT)
    try:
        wait_until(lambda: "waiting for the first checkpoint" in text_of(log), 60, "serve to wait", every=0.2)
    finally:
        p.terminate()
        p.wait(30)
    assert p.returncode == 0, text_of(log)
    assert not os.path.exists(tmp_path / "nothing")  # waited for it, made nothing
