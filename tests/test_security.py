"""CURVE: with --service.keys only the listed actors and clients get in; a peer without a
valid key gets nothing and nothing it sends is accepted; no plain listening beyond loopback."""
import glob
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import run_cmd
from procs import metrics_rows

from doomfleet_client import PolicyClient, PolicyServerError

pytestmark = pytest.mark.slow


def last_row(root):
    runs = glob.glob(os.path.join(root, "basic__dqn__*"))
    return (metrics_rows(runs[0]) or [{}])[-1] if runs else {}


def actor(port, keys=None):
    cmd = [sys.executable, "-m", "actor", "--learner", f"tcp://127.0.0.1:{port}", "--workers", "1"]
    return subprocess.Popen(cmd + (["--keys", keys] if keys else []), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)


def impersonate(port, keys_dir, victim):
    """With a listed key, send a valid first chunk under the victim's actor id, before and after
    registering an actor id of its own."""
    import zmq

    from common.config import Config
    from common.scenario import obs_spec
    from common.security import client_keys
    from common.sockets import connected
    from protos import encode

    cfg = Config()
    cfg.env.scenario, cfg.env.frame_skip = "basic", 4
    spec = obs_spec(cfg.env)
    frames = np.zeros((spec.history + spec.frames_per_step, spec.height, spec.width), np.uint8)
    chunk = encode("experience", {"actor_id": victim, "episode_id": 7, "seq": 0, "first": True, "terminal": False,
                                  "truncated": False, "n_steps": 1, "policy_version": 0, "chunk": 0},
                   {"frames": frames, "actions": np.zeros(1, np.int32), "rewards": np.zeros(1, np.float32),
                    "raw_rewards": np.zeros(1, np.float32)})
    ctx = zmq.Context()
    keys = client_keys(keys_dir)
    try:
        push = connected(ctx, zmq.PUSH, f"tcp://127.0.0.1:{port + 1}", curve=keys)
        push.send_multipart(chunk)  # 1: from a key that registered no one
        control = connected(ctx, zmq.DEALER, f"tcp://127.0.0.1:{port}", identity=b"impostor", curve=keys)
        control.send_multipart(encode("hello", {"actor_id": "impostor", "host": "h", "pid": 1, "role": "actor", "next_chunk": 0}))
        assert control.poll(5000)  # its own id registers: the key is listed
        push.send_multipart(chunk)  # 2: from a key that registered another actor
        time.sleep(1)
    finally:
        ctx.destroy(linger=0)


def test_only_listed_keys_get_in(tmp_path, base_port):
    keys, other = str(tmp_path / "keys"), str(tmp_path / "other")
    for out in (keys, other):
        assert run_cmd([sys.executable, "-m", "doomfleet.cli", "keys", out, "--actors", "2", "--clients", "1"],
                       timeout=60).returncode == 0
    root = str(tmp_path / "runs")
    learner = subprocess.Popen([sys.executable, "-m", "learner", "--env.scenario", "basic", "--env.frame_skip", "4",
                                "--dqn.learning_starts", "1000000", "--run.progress_interval_s", "0.3",
                                "--service.keys", f"{keys}/learner", "--run.run_root", root,
                                "--service.port", str(base_port)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    procs = [actor(base_port, f"{keys}/actor1"), actor(base_port), actor(base_port, f"{other}/actor1")]
    try:
        end = time.time() + 90
        while time.time() < end and last_row(root).get("charts/observations", 0) < 60:
            time.sleep(0.3)
        time.sleep(2)  # time enough for the others to have joined, were they able to
        row = last_row(root)
        assert row.get("charts/observations", 0) >= 60  # the listed actor's experience arrives
        assert row["charts/actors"] == 1  # the keyless and the unlisted actor never registered
        assert row["charts/rejected"] == 0  # nothing they sent was even read
        assert all(p.poll() is None for p in procs)  # they wait, rather than crash
        addr = f"tcp://127.0.0.1:{base_port + 3}"
        with PolicyClient(addr, keys=f"{keys}/client1") as c:
            assert c.info()["algo"] == "dqn"
            assert c.act(np.zeros((6, 60, 80), np.uint8))["action"] in (0, 1, 2)
        for bad in (None, f"{other}/client1"):
            with PolicyClient(addr, timeout_s=0.5, retries=0, keys=bad) as c, pytest.raises(PolicyServerError):
                c.info()
        # a listed key cannot write another actor's episodes: actor2's key, actor1's id
        (run_dir,) = glob.glob(os.path.join(root, "basic__dqn__*"))
        with open(os.path.join(run_dir, "actors.json")) as fh:
            (victim,) = [a["actor_id"] for a in json.load(fh)["actors"]]
        impersonate(base_port, f"{keys}/actor2", victim)
        end = time.time() + 10
        while time.time() < end and last_row(root).get("rejected/wrong_peer", 0) < 2:
            time.sleep(0.3)
        assert last_row(root).get("rejected/wrong_peer") == 2, last_row(root)
    finally:
        for p in procs:
            p.send_signal(signal.SIGTERM)
        learner.send_signal(signal.SIGINT)
        learner.wait(60)
        for p in procs:
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                p.kill()


def test_no_plain_listening_beyond_loopback(tmp_path, base_port):
    r = run_cmd([sys.executable, "-m", "learner", "--service.host", "0.0.0.0", "--service.port", str(base_port),
                 "--run.run_root", str(tmp_path)], timeout=60)
    assert r.returncode != 0 and "refusing to listen on 0.0.0.0 without authentication" in r.stderr
    assert "doomfleet keys" in r.stderr and "Traceback" not in r.stderr
