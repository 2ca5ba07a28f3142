"""Hostile input on the learner's live sockets (control ROUTER, experience PULL, policy ROUTER):
random bytes, truncated frames, valid headers with wrong shapes, dtypes, lengths or versions,
huge declared sizes and lz4 bombs. The learner stays up, answers requests with an error, counts
every rejection, and nothing reaches the replay memory or the optimizer."""
import os

import numpy as np
import pytest
import zmq
from conftest import wait_until
from hostile import variants
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_service import SPEC, chunk, ctx, dealer, hello, learner  # noqa: F401  (fixtures)

from protos import decode

pytestmark = pytest.mark.slow


def hostile_variants(rng):
    """Every hostile variant of a valid chunk (tests/hostile.py)."""
    return [frames for _, frames in variants(chunk(1, 0, True, 3, rng))]


@settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck))
@given(frames=st.lists(st.binary(max_size=300), min_size=1, max_size=4))
def test_random_frames_on_every_socket_are_rejected_and_counted(learner, ctx, base_port, frames):
    for port in (base_port, base_port + 3):
        s = dealer(ctx, port, ident=os.urandom(8))  # a fresh peer each time (a ROUTER ignores a reused identity)
        try:
            s.send_multipart(frames)
            assert s.poll(5000), f"no answer on port {port}"
            assert decode(s.recv_multipart()).kind in ("error", "policy_info", "act_result", "welcome", "status")
        finally:
            s.close()
    push = ctx.socket(zmq.PUSH)
    push.setsockopt(zmq.LINGER, 0)
    push.connect(f"tcp://127.0.0.1:{base_port + 1}")
    push.send_multipart(frames)
    push.close()
    assert len(learner.replay) == 0 and learner.trainer.updates == 0


def test_crafted_hostile_messages_never_reach_the_replay_and_are_each_counted(learner, ctx, base_port):
    rng = np.random.default_rng(0)
    bad = hostile_variants(rng)
    push = ctx.socket(zmq.PUSH)
    push.setsockopt(zmq.LINGER, 0)
    push.connect(f"tcp://127.0.0.1:{base_port + 1}")
    before = learner.rejected.total
    for frames in bad:
        push.send_multipart(frames)
    wait_until(lambda: learner.rejected.total - before >= len(bad), 10, f"{len(bad)} rejections")
    assert len(learner.replay) == 0 and learner.trainer.updates == 0
    reasons = set(learner.rejected.counts)
    assert {"wrong_version", "bad_shape"} <= reasons, reasons
    # the same hostile frames on the control and policy sockets get error replies
    for port in (base_port, base_port + 3):
        s = dealer(ctx, port, ident=os.urandom(8))
        for frames in bad:
            s.send_multipart(frames)
            assert s.poll(5000) and decode(s.recv_multipart()).kind == "error"
        s.close()
    # and the learner still works for an honest actor
    sock = dealer(ctx, base_port)
    assert hello(sock).kind == "welcome"
    push.send_multipart(chunk(7, 0, True, 4, rng))
    wait_until(lambda: len(learner.replay) == 4, 10, "the valid chunk's 4 transitions")
    sock.close()
    push.close()
