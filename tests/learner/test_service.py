"""The learner service over real loopback sockets, driven by a protocol peer written from
protos/ (as a third-party actor would be)."""
import threading

import numpy as np
import pytest
import zmq
from conftest import wait_until

from common.config import Config
from common.networks import load_arrays
from learner.algos.dqn.networks import QNetwork
from learner.cli import compose
from protos import decode, encode
from protos.experience import ObsSpec

SPEC = ObsSpec(60, 80, 6, 6, 3)


def running(cfg: Config, tmp_path):
    """A learner for `basic` (with its policy service) turning its loop in a thread; stopped
    and joined when the generator is closed."""
    run_dir = tmp_path / "run"
    (run_dir / "checkpoints").mkdir(parents=True)
    ln = compose(cfg, str(run_dir), SPEC, ["MOVE_LEFT", "MOVE_RIGHT", "ATTACK"])
    t = threading.Thread(target=ln.run, daemon=True)
    t.start()
    yield ln
    ln.stopping = True
    t.join(15)
    assert not t.is_alive()


@pytest.fixture
def learner(tmp_path, base_port):
    cfg = Config()
    cfg.env.scenario = "basic"
    cfg.service.port = base_port
    cfg.dqn.learning_starts = 64
    cfg.dqn.batch_size = 8
    cfg.dqn.replay_ratio = 0
    cfg.run.chunk_steps = 40  # the peer below sends chunks of up to 40 steps
    cfg.run.publish_interval_s = 0.1
    cfg.run.progress_interval_s = 0.5
    cfg.run.total_observations = 10**9
    yield from running(cfg, tmp_path)


@pytest.fixture
def ctx():
    c = zmq.Context()
    yield c
    c.destroy(linger=0)


def dealer(ctx, port, ident=b"peer-1"):
    s = ctx.socket(zmq.DEALER)
    s.setsockopt(zmq.IDENTITY, ident)
    s.setsockopt(zmq.LINGER, 0)
    s.connect(f"tcp://127.0.0.1:{port}")
    return s


def ask(sock, kind, meta, expect):
    """Send a request and return its answer, skipping the credits the learner returns for
    experience chunks."""
    sock.send_multipart(encode(kind, meta))
    while True:
        assert sock.poll(5000), f"no answer to {kind}"
        msg = decode(sock.recv_multipart(), expect=(expect, "credit"))
        if msg.kind != "credit":
            return msg


def hello(sock, actor_id="peer-1"):
    return ask(sock, "hello", {"actor_id": actor_id, "host": "test", "pid": 1, "role": "actor", "next_chunk": 0},
               "welcome")


def chunk(episode, seq, first, n, rng, actor_id="peer-1", truncated=False, number=None):
    frames = rng.integers(0, 255, (6 * first + 6 * n, 60, 80), dtype=np.uint8)
    meta = {"actor_id": actor_id, "episode_id": episode, "seq": seq, "first": first, "terminal": False,
            "truncated": truncated, "n_steps": n, "policy_version": 0, "chunk": seq if number is None else number}
    if truncated:
        meta["episode"] = {"score": -3.0, "raw_score": -40.0, "steps": 20, "frames": 120, "kills": 0}
    return encode("experience", meta, {"frames": frames, "actions": rng.integers(0, 3, n).astype(np.int32),
                                        "rewards": -np.ones(n, np.float32), "raw_rewards": -np.ones(n, np.float32)})


def test_hello_gets_the_run_config_and_a_weights_snapshot_that_fits(learner, ctx, base_port):
    s = dealer(ctx, base_port)
    w = hello(s)
    assert w.meta["ports"] == {"experience": base_port + 1, "weights": base_port + 2}
    assert w.meta["net"] == {"arch": "mnih2013", "head": "q", "history": 6, "height": 60, "width": 80, "n_actions": 3}
    assert w.meta["settings"]["env"]["scenario"] == "basic"
    snap = ask(s, "weights_request", {"actor_id": "peer-1", "have_version": 0}, "weights")
    assert snap.meta["version"] >= 1
    load_arrays(QNetwork("mnih2013", 6, 60, 80, 3), snap.arrays)


def test_unknown_actor_is_told_to_register(learner, ctx, base_port):
    s = dealer(ctx, base_port, b"stranger")
    beat = {"actor_id": "stranger", "frames": 0, "episodes": 0, "version": 0, "dropped": 0}
    assert ask(s, "heartbeat", beat, "status").meta["registered"] is False
    hello(s, "stranger")
    assert ask(s, "heartbeat", beat, "status").meta["registered"] is True


def test_malformed_control_message_gets_an_error_and_the_learner_carries_on(learner, ctx, base_port):
    s = dealer(ctx, base_port)
    s.send_multipart([b"\xc1garbage"])
    assert s.poll(5000)
    err = decode(s.recv_multipart(), expect="error")
    assert err.meta["reason"] == "bad_header"
    assert learner.rejected.counts["bad_header"] == 1
    hello(s)  # still serving


def test_experience_trains_and_new_weights_reach_a_late_subscriber(learner, ctx, base_port):
    s = dealer(ctx, base_port)
    hello(s)
    push = ctx.socket(zmq.PUSH)
    push.setsockopt(zmq.LINGER, 0)
    push.connect(f"tcp://127.0.0.1:{base_port + 1}")
    rng = np.random.default_rng(0)
    push.send_multipart(chunk(1, 0, True, 40, rng))
    push.send_multipart(chunk(1, 1, False, 40, rng, truncated=True))
    push.send_multipart([b"not a message"])  # rejected, counted, harmless
    wait_until(lambda: learner.trainer.updates > 5, 10, "more than 5 updates", every=0.05)
    assert len(learner.replay) == 80 and learner.c.episodes == 1
    assert learner.rejected.total == 1
    grants = []
    while s.poll(200):  # a credit back for each chunk read: send_window (2) beyond it
        grants.append(decode(s.recv_multipart(), expect="credit").meta["upto"])
    assert grants == [3, 4]
    # a subscriber that joins late sees a current broadcast within a second
    sub = ctx.socket(zmq.SUB)
    sub.setsockopt(zmq.SUBSCRIBE, b"")
    sub.connect(f"tcp://127.0.0.1:{base_port + 2}")
    assert sub.poll(1000)
    got = decode(sub.recv_multipart(), expect="weights")
    assert got.meta["version"] > 1
    # and a snapshot request returns the newest version at once
    snap = ask(s, "weights_request", {"actor_id": "peer-1", "have_version": 0}, "weights")
    assert snap.meta["version"] >= got.meta["version"]


def test_hello_whose_actor_id_is_not_the_socket_identity_is_refused(learner, ctx, base_port):
    s = dealer(ctx, base_port, b"someone-else")
    err = ask(s, "hello", {"actor_id": "peer-1", "host": "test", "pid": 1, "role": "actor", "next_chunk": 0}, "error")
    assert err.meta["reason"] == "bad_identity" and err.meta["kind"] == "hello"
    assert "identity" in err.meta["detail"]
    assert learner.rejected.counts["bad_identity"] == 1
    assert "peer-1" not in learner.actors


def test_credits_are_grants_a_repeated_hello_cannot_inflate_and_unregistered_ids_are_refused(learner, ctx,
                                                                                             base_port):
    s = dealer(ctx, base_port)
    assert hello(s).meta["credit_upto"] == 2  # next_chunk 0 + send_window 2
    push = ctx.socket(zmq.PUSH)
    push.setsockopt(zmq.LINGER, 0)
    push.connect(f"tcp://127.0.0.1:{base_port + 1}")
    rng = np.random.default_rng(1)
    push.send_multipart(chunk(1, 0, True, 4, rng, number=0))
    assert decode(s.recv_multipart(), expect="credit").meta["upto"] == 3
    # hellos that waited in a queue (an older next_chunk) leave the grant where it is
    for _ in range(3):
        assert hello(s).meta["credit_upto"] == 3
    # a chunk beyond the grant is dropped, answered, counted, and moves nothing
    push.send_multipart(chunk(1, 1, False, 4, rng, number=9))
    err = decode(s.recv_multipart(), expect="error").meta
    assert (err["reason"], err["chunk"], err["seq"], err["kind"]) == ("over_window", 9, 1, "experience")
    assert decode(s.recv_multipart(), expect="credit").meta["upto"] == 3
    assert learner.actors.get("peer-1")["over_window"] == 1
    # the same step, inside the grant, is taken: the open episode was left as it was
    push.send_multipart(chunk(1, 1, False, 4, rng, number=1))
    assert decode(s.recv_multipart(), expect="credit").meta["upto"] == 4
    wait_until(lambda: len(learner.replay) == 8, 10, "the 8 steps in the replay memory", every=0.05)
    # an actor id that never said hello: refused, told so, not trained on
    ghost = dealer(ctx, base_port, b"ghost")
    ghost.send_multipart(encode("heartbeat", {"actor_id": "ghost", "frames": 0, "episodes": 0, "version": 0,
                                              "dropped": 0}))
    assert decode(ghost.recv_multipart(), expect="status").meta["registered"] is False
    push.send_multipart(chunk(2, 0, True, 4, rng, actor_id="ghost", number=0))
    assert ghost.poll(5000)
    assert decode(ghost.recv_multipart(), expect="error").meta["reason"] == "unregistered"
    assert learner.rejected.counts["unregistered"] == 1 and len(learner.replay) == 8


def test_a_composed_learners_settings_are_read_only(tmp_path, base_port):
    """Composition freezes the settings: no part can rewrite what another read (a rank's ports
    and the device are a Placement's, learner/placement.py)."""
    from common.config import ConfigError

    cfg = Config()
    cfg.env.scenario = "basic"
    cfg.service.port, cfg.service.policy_service = base_port, False
    ln = compose(cfg, str(tmp_path / "run"), SPEC, ["MOVE_LEFT", "MOVE_RIGHT", "ATTACK"])
    with pytest.raises(ConfigError, match="read-only"):
        ln.cfg.service.port = base_port + 1
    with pytest.raises(ConfigError, match="read-only"):
        cfg.run.device = "cpu"
    assert ln.placement.ports.control == base_port and ln.placement.device.device.type == "cpu"
    again = cfg.thawed_copy()
    again.run.epochs = 2  # a copy is anyone's to change
    assert again.run.epochs == 2 and cfg.run.epochs == 20
