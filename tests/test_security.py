"""CURVE: with --service.keys only the listed actors and clients get in; a peer without a
valid key gets nothing and nothing it sends is accepted; no plain listening beyond loopback."""
import glob
import json
import os
import signal
import subprocess
import sys

import numpy as np
import pytest
import zmq
from conftest import run_cmd, wait_until
from procs import metrics_rows

from doomfleet_client import PolicyClient, PolicyServerError

pytestmark = pytest.mark.slow


def last_row(root):
    runs = glob.glob(os.path.join(root, "basic__dqn__*"))
    return (metrics_rows(runs[0]) or [{}])[-1] if runs else {}


def row_count(root):
    runs = glob.glob(os.path.join(root, "basic__dqn__*"))
    return len(metrics_rows(runs[0])) if runs else 0


def logged(cmd, log):
    """A process whose stderr (its log) goes to the file `log`."""
    with open(log, "w") as fh:
        return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=fh)


def actor(port, log, keys=None, health_port=None):
    cmd = [sys.executable, "-m", "actor", "--learner", f"tcp://127.0.0.1:{port}", "--workers", "1"]
    if health_port:
        cmd += ["--health-port", str(health_port), "--stale-s", "3"]
    return logged(cmd + (["--keys", keys] if keys else []), log)


def probe(port, path):
    """(status, body) of an actor's health endpoint; (None, reason) while it does not answer."""
    import urllib.error
    import urllib.request

    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}{path}", timeout=5) as r:
            return r.status, r.read().decode()
    except urllib.error.HTTPError as e:
        return e.code, e.read().decode()
    except OSError as e:
        return None, str(e)


def read(path):
    with open(path) as fh:
        return fh.read()


HANDSHAKE = {zmq.EVENT_HANDSHAKE_SUCCEEDED: "accepted", zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL: "refused",
             zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL: "refused", zmq.EVENT_HANDSHAKE_FAILED_AUTH: "refused"}


def knock(address, kind, keys=None, send=None):
    """Connect to one of the learner's sockets as an actor would (CURVE with `keys`, plain
    without), queue `send` (it leaves only on a completed handshake), and say how the learner
    answered the handshake, as the connecting side's socket monitor saw it: 'accepted' or
    'refused' (None: no answer in 10 s)."""
    from zmq.utils.monitor import recv_monitor_message

    from common.security import as_client

    ctx = zmq.Context()
    try:
        s = ctx.socket(kind)
        s.setsockopt(zmq.LINGER, 0)
        as_client(s, keys)
        monitor = s.get_monitor_socket(sum(HANDSHAKE))
        s.connect(address)
        if send is not None:
            s.send_multipart(send)
        if monitor.poll(10_000):
            return HANDSHAKE[recv_monitor_message(monitor)["event"]]
        return None
    finally:
        ctx.destroy(linger=0)


def experience_chunk(actor_id):
    """A valid first chunk of the basic scenario's DQN experience, sent as `actor_id`."""
    from common.config import Config
    from common.scenario import obs_spec
    from protos import encode

    cfg = Config()
    cfg.env.scenario, cfg.env.frame_skip = "basic", 4
    spec = obs_spec(cfg.env)
    frames = np.zeros((spec.history + spec.frames_per_step, spec.height, spec.width), np.uint8)
    return encode("experience", {"actor_id": actor_id, "episode_id": 7, "seq": 0, "first": True, "terminal": False,
                                 "truncated": False, "n_steps": 1, "policy_version": 0, "chunk": 0},
                  {"frames": frames, "actions": np.zeros(1, np.int32), "rewards": np.zeros(1, np.float32),
                   "raw_rewards": np.zeros(1, np.float32)})


def hello(actor_id):
    from protos import encode

    return encode("hello", {"actor_id": actor_id, "host": "h", "pid": 1, "role": "actor", "next_chunk": 0})


def impersonate(port, keys_dir, victim, root):
    """With a listed key, send a valid first chunk under the victim's actor id, before and after
    registering an actor id of its own; the sockets stay open until the learner has counted both."""
    from common.security import client_keys
    from common.sockets import connected

    chunk = experience_chunk(victim)
    ctx = zmq.Context()
    keys = client_keys(keys_dir)
    try:
        push = connected(ctx, zmq.PUSH, f"tcp://127.0.0.1:{port + 1}", curve=keys)
        push.send_multipart(chunk)  # 1: from a key that registered no one
        control = connected(ctx, zmq.DEALER, f"tcp://127.0.0.1:{port}", identity=b"impostor", curve=keys)
        control.send_multipart(hello("impostor"))
        assert control.poll(5000)  # its own id registers: the key is listed
        push.send_multipart(chunk)  # 2: from a key that registered another actor
        wait_until(lambda: last_row(root).get("wire/rejected/wrong_peer", 0) >= 2, 30, "both chunks refused as wrong_peer")
    finally:
        ctx.destroy(linger=0)


def unlisted(folder, own, learner_key):
    """A key folder with the key pair of `own` (another deployment's) and this learner's public
    key: it reaches this learner, which does not list it."""
    import shutil

    shutil.copytree(own, folder)
    shutil.copy(learner_key, os.path.join(folder, "learner.key"))
    return str(folder)


def test_only_listed_keys_get_in(tmp_path, base_port):
    from common.security import client_keys

    keys, other = str(tmp_path / "keys"), str(tmp_path / "other")
    for out in (keys, other):
        assert run_cmd([sys.executable, "-m", "doomfleet.cli", "keys", out, "--actors", "2", "--clients", "1"],
                       timeout=60).returncode == 0
    # another deployment's keys know another learner; these are theirs, made out to this learner
    unlisted_actor = unlisted(tmp_path / "unlisted_actor", f"{other}/actor1", f"{keys}/actor1/learner.key")
    unlisted_knock = unlisted(tmp_path / "unlisted_knock", f"{other}/actor2", f"{keys}/actor1/learner.key")
    unlisted_client = unlisted(tmp_path / "unlisted_client", f"{other}/client1", f"{keys}/client1/learner.key")
    root, logs = str(tmp_path / "runs"), tmp_path / "logs"
    logs.mkdir()
    learner = logged([sys.executable, "-m", "learner", "--env.scenario", "basic", "--env.frame_skip", "4",
                      "--dqn.learning_starts", "1000000", "--run.progress_interval_s", "0.3",
                      "--service.keys", f"{keys}/learner", "--run.run_root", root, "--service.port", str(base_port)],
                     logs / "learner.log")
    procs = []
    try:
        wait_until(lambda: "listening on" in read(logs / "learner.log"), 60, "the learner to listen")
        # started once the learner listens, so every attempt of theirs meets it
        listed_health, unlisted_health = base_port + 5, base_port + 6
        procs = [actor(base_port, logs / "keyless.log"),
                 actor(base_port, logs / "unlisted.log", unlisted_actor, unlisted_health),
                 actor(base_port, logs / "foreign.log", f"{other}/actor1")]
        # What shows that nothing else got in is meant: the learner answers handshakes, accepting
        # a listed key and refusing no key, an unlisted one and another deployment's, each with a
        # hello or a chunk queued that would be read (and counted, or register someone) had the
        # handshake passed...
        control, experience = f"tcp://127.0.0.1:{base_port}", f"tcp://127.0.0.1:{base_port + 1}"
        assert knock(control, zmq.DEALER, client_keys(f"{keys}/actor2")) == "accepted"
        for name, bad in (("plain", None), ("unlisted", client_keys(unlisted_knock)),
                          ("foreign", client_keys(f"{other}/actor2"))):
            assert knock(control, zmq.DEALER, bad, hello(f"{name}-intruder")) == "refused", name
            assert knock(experience, zmq.PUSH, bad, experience_chunk(f"{name}-intruder")) == "refused", name
        # ...and the keyless, unlisted and foreign actor processes did try: each logs that it is
        # still waiting for a welcome only after a whole attempt (seconds of it) went unanswered
        for name in ("keyless", "unlisted", "foreign"):
            wait_until(lambda: "waiting for the learner" in read(logs / f"{name}.log"), 60,
                       f"the {name} actor to have tried and waited")
        # the unlisted one was refused in the handshake, and says so and what to do (a foreign key
        # is answered with nothing at all: its waiting line asks whether --keys fits this learner)
        wait_until(lambda: "refused this actor's key" in read(logs / "unlisted.log"), 30, "the unlisted actor's error")
        assert "add the actor's public key" in read(logs / "unlisted.log")
        wait_until(lambda: "does --keys hold this learner's public key" in read(logs / "foreign.log"), 60,
                   "the foreign actor's hint")
        # the listed actor joins the three still trying; started only now, its game does not play
        # through the seconds the foreign actor's hint takes (its sixth unanswered attempt)
        procs.insert(0, actor(base_port, logs / "listed.log", f"{keys}/actor1", listed_health))
        wait_until(lambda: last_row(root).get("run/observations", 0) >= 60, 90, "the listed actor's experience")
        # their probes tell them apart: alive both, ready only the one the learner talks to
        assert probe(listed_health, "/healthz")[0] == probe(unlisted_health, "/healthz")[0] == 200
        assert probe(listed_health, "/readyz")[0] == 200, probe(listed_health, "/readyz")
        code, body = probe(unlisted_health, "/readyz")
        assert code == 503 and "no word from the learner" in body and "list this actor's key" in body, (code, body)
        n = row_count(root)
        wait_until(lambda: row_count(root) >= n + 2, 30, "a metrics row written after all those attempts")
        row = last_row(root)
        assert row.get("run/observations", 0) >= 60  # the listed actor's experience arrives
        assert row["actors/live"] == 1  # the keyless, unlisted and foreign actors never registered
        assert row["wire/rejected"] == 0  # nothing they sent was even read
        assert all(p.poll() is None for p in procs)  # they wait, rather than crash
        assert not any("Traceback" in read(logs / f"{name}.log") for name in ("keyless", "unlisted", "foreign"))
        addr = f"tcp://127.0.0.1:{base_port + 3}"
        with PolicyClient(addr, keys=f"{keys}/client1") as c:
            assert c.info()["algo"] == "dqn"
            assert c.act(np.zeros((6, 60, 80), np.uint8))["action"] in (0, 1, 2)
        for bad in (None, unlisted_client, f"{other}/client1"):
            with PolicyClient(addr, timeout_s=0.5, retries=0, keys=bad) as c, pytest.raises(PolicyServerError):
                c.info()
        # a listed key cannot write another actor's episodes: actor2's key, actor1's id
        (run_dir,) = glob.glob(os.path.join(root, "basic__dqn__*"))
        with open(os.path.join(run_dir, "actors.json")) as fh:
            (victim,) = [a["actor_id"] for a in json.load(fh)["actors"]]
        impersonate(base_port, f"{keys}/actor2", victim, root)
        assert last_row(root).get("wire/rejected/wrong_peer") == 2, last_row(root)
        # a learner gone: the listed actor waits for it, alive and no longer ready (--stale-s 3)
        learner.send_signal(signal.SIGKILL)
        learner.wait(30)
        wait_until(lambda: probe(listed_health, "/readyz")[0] == 503, 30, "the listed actor's readiness to lapse")
        assert "no word from the learner for" in probe(listed_health, "/readyz")[1]
        assert probe(listed_health, "/healthz")[0] == 200 and procs[0].poll() is None
    finally:
        for p in procs:
            p.send_signal(signal.SIGTERM)
        if learner.poll() is None:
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


def test_a_client_added_later_gets_in_through_a_folder_of_authorized_keys(tmp_path, base_port):
    """The Kubernetes way (deploy/README.md): `doomfleet keys OUT --add-clients 1` makes client2
    for the same learner key; the learner's Secret holds its own pair, and a second Secret every
    authorized public key, mounted whole at --service.authorized (so a key added to it needs no
    list of items to reach the pod). client2 gets in; a key never added does not."""
    import shutil

    keys = str(tmp_path / "keys")
    make = [sys.executable, "-m", "doomfleet.cli", "keys", keys]
    assert run_cmd([*make, "--actors", "1", "--clients", "1"], timeout=60).returncode == 0
    again = run_cmd([*make, "--clients", "1"], timeout=60)
    assert again.returncode == 2 and "--add-clients" in again.stderr  # never overwritten
    added = run_cmd([*make, "--add-clients", "1"], timeout=60)
    assert added.returncode == 0, added.stderr
    assert added.stdout.split() == [f"{keys}/client2"]
    assert filecmp_same(f"{keys}/client2/learner.key", f"{keys}/learner/learner.key")
    own, authorized = tmp_path / "secret-learner", tmp_path / "secret-authorized"  # the two mounts
    own.mkdir()
    for f in ("learner.key", "learner.key_secret"):
        shutil.copy(f"{keys}/learner/{f}", own)
    shutil.copytree(f"{keys}/learner/authorized", authorized)
    assert sorted(os.listdir(authorized)) == ["actor1.key", "client1.key", "client2.key"]
    never = str(tmp_path / "never")
    assert run_cmd([sys.executable, "-m", "doomfleet.cli", "keys", never], timeout=60).returncode == 0
    log = tmp_path / "learner.log"
    learner = logged([sys.executable, "-m", "learner", "--env.scenario", "basic", "--dqn.learning_starts", "1000000",
                      "--service.keys", str(own), "--service.authorized", str(authorized),
                      "--run.run_root", str(tmp_path / "runs"), "--service.port", str(base_port)], log)
    try:
        wait_until(lambda: "listening on" in read(log), 60, "the learner to listen")
        addr = f"tcp://127.0.0.1:{base_port + 3}"
        with PolicyClient(addr, keys=f"{keys}/client2") as c:
            assert c.info()["algo"] == "dqn"
        shutil.copy(f"{keys}/learner/learner.key", f"{never}/client1/learner.key")  # made out to this learner
        with PolicyClient(addr, timeout_s=0.5, retries=0, keys=f"{never}/client1") as c, pytest.raises(PolicyServerError):
            c.info()
    finally:
        learner.send_signal(signal.SIGINT)
        learner.wait(60)


def filecmp_same(a, b) -> bool:
    import filecmp

    return filecmp.cmp(a, b, shallow=False)
