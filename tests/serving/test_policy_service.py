"""The policy service as users meet it: `doomfleet serve` in its own process, PolicyClient over
loopback. Info, act and batches, raw screens and sessions against what an actor would do,
session expiry, malformed requests, a server that is down or restarted."""
import json
import subprocess
import sys
import time

import numpy as np
import pytest
import torch
import zmq

from actor.env import DoomEnv
from actor.policy import Policy
from common import checkpoint
from common.config import Config, EnvConfig
from common.networks import build_network, to_arrays
from doomfleet_client import PolicyClient, PolicyServerError

pytestmark = pytest.mark.slow

ENV = EnvConfig(scenario="basic", max_episode_frames=0, frame_skip=4)
NET = {"arch": "mnih2013", "head": "q", "history": 6, "height": 60, "width": 80, "n_actions": 3}


def make_run(folder, algo):
    cfg = Config()
    cfg.env = ENV
    cfg.run.algo = algo
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "config.json").write_text(json.dumps(cfg.to_dict()))
    net = dict(NET, head="lstm_actor_critic", lstm_size=32) if algo == "a3c" else dict(NET)
    torch.manual_seed(3)
    model = build_network(net)
    key = "online" if algo == "dqn" else "model"
    path = checkpoint.save(str(folder / "checkpoints"), "ckpt_1.pt",
                           {"algo": {key: model.state_dict()}, "algo_name": algo, "net": net, "policy_key": key,
                            "counters": {"version": 7}})
    return path, model, net


class Server:
    def __init__(self, ckpt, port, *extra):
        self.cmd = [sys.executable, "-m", "doomfleet.cli", "serve", "--checkpoint", ckpt, "--port", str(port), *extra]
        self.start()

    def start(self):
        self.p = subprocess.Popen(self.cmd, stderr=subprocess.PIPE, text=True)
        line = self.p.stderr.readline()
        assert "serving" in line, line + self.p.stderr.read()

    def stop(self):
        if self.p.poll() is None:
            self.p.kill()
        self.p.wait()


@pytest.fixture
def dqn_server(tmp_path, base_port):
    ckpt, model, net = make_run(tmp_path / "dqn", "dqn")
    s = Server(ckpt, base_port)
    yield s, model, net, f"tcp://127.0.0.1:{base_port}"
    s.stop()


@pytest.fixture
def a3c_server(tmp_path, base_port):
    ckpt, model, net = make_run(tmp_path / "a3c", "a3c")
    s = Server(ckpt, base_port + 1, "--session-timeout-s", "1")
    yield s, model, net, f"tcp://127.0.0.1:{base_port + 1}"
    s.stop()


def test_info_act_and_batches_match_the_actor_policy(dqn_server):
    _, model, net, addr = dqn_server
    actor = Policy(net, seed=0)
    actor.load(1, to_arrays(model))
    actor.epsilon = 0.0
    with PolicyClient(addr) as c:
        info = c.info()
        assert info["algo"] == "dqn" and info["version"] == 7
        assert info["action_names"] == ["MOVE_LEFT", "MOVE_RIGHT", "ATTACK"]
        assert info["spec"]["history"] == 6 and (info["spec"]["height"], info["spec"]["width"]) == (60, 80)
        rng = np.random.default_rng(0)
        obs = rng.integers(0, 255, (5, 6, 60, 80), dtype=np.uint8)
        batch = c.act_batch(obs)
        assert len(batch) == 5
        for o, r in zip(obs, batch):
            with torch.no_grad():
                q = model(torch.from_numpy(o)[None])[0].numpy()
            assert r["action"] == actor.act(o)[0] == int(q.argmax())
            np.testing.assert_allclose(r["q"], q, rtol=1e-5, atol=1e-6)
        assert c.act(obs[0])["action"] == batch[0]["action"]


def test_raw_screens_give_the_action_the_actor_takes_on_its_own_stack(dqn_server):
    _, model, net, addr = dqn_server
    env = DoomEnv(ENV, seed=4)
    env.keep_screens = True
    try:
        with PolicyClient(addr) as c, c.session() as s:
            env.reset()
            screens = env.screens  # the first stack's screens
            for _ in range(8):
                raw = s.act(screens)
                pre = c.act(env.stack)
                assert raw["action"] == pre["action"]
                np.testing.assert_array_equal(raw["q"], pre["q"])  # the same stack reached the network
                step = env.step(raw["action"])
                if step.terminal or step.truncated:
                    break
                screens = env.screens
    finally:
        env.close()


def test_sessions_carry_the_lstm_state_and_expire_when_idle(a3c_server):
    _, model, net, addr = a3c_server
    actor = Policy(net, seed=0)
    actor.load(1, to_arrays(model))
    rng = np.random.default_rng(1)
    obs = rng.integers(0, 255, (4, 6, 60, 80), dtype=np.uint8)
    with PolicyClient(addr) as c:
        s = c.session()
        actor.begin_episode()
        for o in obs:  # the server's session steps its LSTM exactly as the actor does
            r = s.act(o, greedy=True)
            with torch.no_grad():
                logits, value, actor.state = actor.model(torch.from_numpy(o)[None, None], actor.state)
            np.testing.assert_allclose(r["probs"], torch.softmax(logits[0, 0], -1).numpy(), rtol=1e-5, atol=1e-6)
            assert r["action"] == int(logits.argmax()) and abs(r["value"] - float(value)) < 1e-5
        fresh = c.act(obs[0], greedy=True)["probs"]  # no session: a fresh state
        assert not np.allclose(s.act(obs[0], greedy=True)["probs"], fresh)  # the session remembers
        s.reset()
        np.testing.assert_allclose(s.act(obs[0], greedy=True)["probs"], fresh, rtol=1e-6)
        s.act(obs[1])
        # Not a wait for something to happen but the behaviour under test: the session sits idle
        # past the server's 1 s timeout (stamped before the reply above, so 2.5 s from here is
        # more than 1 s there). Nothing can be polled meanwhile: a request would use the session.
        time.sleep(2.5)
        np.testing.assert_allclose(s.act(obs[0], greedy=True)["probs"], fresh, rtol=1e-6)


def test_malformed_requests_get_an_error_and_the_server_carries_on(dqn_server):
    server, _, _, addr = dqn_server
    ctx = zmq.Context.instance()
    raw = ctx.socket(zmq.DEALER)
    raw.setsockopt(zmq.LINGER, 0)
    raw.connect(addr)
    try:
        for junk in ([b"\x00garbage"], [b"\x93\x01\x02", b"x" * 100], [b""]):
            raw.send_multipart(junk)
            assert raw.poll(3000), "no reply to a malformed request"
            from protos import decode

            reply = decode(raw.recv_multipart())
            assert reply.kind == "error" and reply.meta["reason"]
    finally:
        raw.close()
    with PolicyClient(addr) as c:
        with pytest.raises(PolicyServerError, match="bad_shape"):
            c.act_batch(np.zeros((2, 6, 30, 40), np.uint8))
        with pytest.raises(PolicyServerError, match="session"):
            c.request("act", {}, {"screens": np.zeros((1, 3, 120, 160), np.uint8)})
        with pytest.raises(PolicyServerError, match="bad_shape"):  # screens come alone (PROTOCOL.md, act)
            c.request("act", {"session": "s1"}, {"screens": np.zeros((1, 3, 120, 160), np.uint8),
                                                 "obs": np.zeros((1, 6, 60, 80), np.uint8)})
        with pytest.raises(PolicyServerError, match="epsilon"):
            c.act(np.zeros((6, 60, 80), np.uint8), epsilon=2.0)
        assert c.act(np.zeros((6, 60, 80), np.uint8))["action"] in (0, 1, 2)
    assert server.p.poll() is None


def test_a_server_that_is_down_gives_a_clear_error_in_bounded_time(base_port):
    c = PolicyClient(f"tcp://127.0.0.1:{base_port + 3}", timeout_s=0.3, retries=1)
    with pytest.raises(PolicyServerError, match="no reply .* after 2 tries"):  # it gave up: it did not hang
        c.info()


def test_a_restarted_server_is_found_again_mid_session(dqn_server):
    server, _, _, addr = dqn_server
    obs = np.zeros((6, 60, 80), np.uint8)
    with PolicyClient(addr, timeout_s=2, retries=5) as c:
        s = c.session()
        before = s.act(obs)
        server.stop()
        server.start()
        after = s.act(obs)  # retried on a fresh socket until the new server answers
        assert after["action"] == before["action"]


def test_the_client_imports_no_torch():
    code = "import sys, doomfleet_client; bad = [m for m in ('torch', 'vizdoom') if m in sys.modules]; print(bad)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == "[]", out.stderr


def test_doomfleet_play_drives_a_local_game_through_the_server(dqn_server):
    _, _, _, addr = dqn_server
    r = subprocess.run([sys.executable, "-m", "doomfleet.cli", "play", "--server", addr, "--episodes", "2"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "episode 2: score" in r.stdout and "weights v7" in r.stdout and "mean score" in r.stdout
    down = subprocess.run([sys.executable, "-m", "doomfleet.cli", "play", "--server", "tcp://127.0.0.1:9",
                           "--timeout-s", "0.3"], capture_output=True, text=True, timeout=60)
    assert down.returncode == 2 and "cannot play: no reply" in down.stderr


def test_the_learner_serves_its_latest_weights_on_port_p_plus_3(tmp_path, base_port):
    import signal

    p = subprocess.Popen([sys.executable, "-m", "learner", "--env.scenario", "basic", "--env.frame_skip", "4",
                          "--run.run_root", str(tmp_path), "--service.port", str(base_port)],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        with PolicyClient(f"tcp://127.0.0.1:{base_port + 3}", timeout_s=5, retries=6) as c:
            info = c.info()
            assert info["algo"] == "dqn" and info["version"] >= 1
            assert info["action_names"] == ["MOVE_LEFT", "MOVE_RIGHT", "ATTACK"]
            r = c.act(np.zeros((6, 60, 80), np.uint8))
            assert r["version"] == info["version"] and r["q"].shape == (3,)
    finally:
        p.send_signal(signal.SIGINT)
        p.communicate(timeout=60)


def test_serve_has_a_key_pair_of_its_own_and_admits_the_clients_with_it(tmp_path, base_port):
    """`doomfleet keys` makes OUT/policy for `doomfleet serve --keys`: the policy service's host
    holds no secret key of the learner's (it could not pose as the learner to actors); clients
    name its public key with server_key="policy.key"."""
    ckpt, _, _ = make_run(tmp_path / "dqn", "dqn")
    keys = tmp_path / "keys"
    r = subprocess.run([sys.executable, "-m", "doomfleet.cli", "keys", str(keys)], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in (keys / "policy").iterdir()) == ["authorized", "policy.key", "policy.key_secret"]
    assert sorted(p.name for p in (keys / "policy" / "authorized").iterdir()) == ["client1.key"]  # no actor's
    assert (keys / "client1" / "policy.key").read_bytes() == (keys / "policy" / "policy.key").read_bytes()
    s = Server(ckpt, base_port, "--keys", str(keys / "policy"))
    addr = f"tcp://127.0.0.1:{base_port}"
    try:
        with PolicyClient(addr, keys=str(keys / "client1"), server_key="policy.key") as c:
            assert c.info()["version"] == 7
        # a client that takes it for the learner (learner.key) completes no handshake
        with PolicyClient(addr, timeout_s=0.5, retries=0, keys=str(keys / "client1")) as c, \
                pytest.raises(PolicyServerError):
            c.info()
    finally:
        s.stop()
