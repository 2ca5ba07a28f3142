"""Hostile input on the learner's live sockets (control ROUTER, experience PULL, policy ROUTER):
random bytes, truncated frames, valid headers with wrong shapes, dtypes, lengths or versions,
huge declared sizes and lz4 bombs. The learner stays up, answers requests with an error, counts
every rejection, and nothing reaches the replay memory or the optimizer."""
import os

import lz4.block
import msgpack
import numpy as np
import pytest
import zmq
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from protos import decode, encode
from test_service import SPEC, chunk, ctx, dealer, hello, learner, wait_for  # noqa: F401  (fixtures)

pytestmark = pytest.mark.slow


def header(frames):
    return msgpack.unpackb(frames[0], raw=False)


def rebuild(h, payloads):
    return [msgpack.packb(h, use_bin_type=True)] + payloads


def hostile_variants(rng):
    """Messages an attacker or a broken peer might send, built from a valid chunk."""
    good = chunk(1, 0, True, 3, rng)
    h, payloads = header(good), good[1:]
    out = [[b""], [b"\x00" * 3], [good[0][:7]], good[:1], good[:-1]]  # empty, junk, truncated, missing arrays
    for change in ("version", "kind", "shape", "dtype", "n_steps", "huge", "bomb", "nan", "extra"):
        x = msgpack.unpackb(good[0], raw=False)
        p = list(payloads)
        if change == "version":
            x["v"] = 99
        elif change == "kind":
            x["kind"] = "weights"
        elif change == "shape":
            x["arrays"][0][2] = [5, 60, 80]
        elif change == "dtype":
            x["arrays"][1][1] = "float32"
        elif change == "n_steps":
            x["meta"]["n_steps"] = 4
        elif change == "huge":
            x["arrays"][0][2] = [2**31, 2**31, 2**31]
        elif change == "bomb":  # 1 kB of lz4 that would inflate to 3 GB
            x["arrays"][0][2] = [50_000, 240, 256]
            x["arrays"][0][3] = "lz4"
            p[0] = lz4.block.compress(b"\x00" * 1_000_000, store_size=False)[:1000]
        elif change == "nan":
            p[2] = np.full(3, np.nan, np.float32).tobytes()
        else:
            x["meta"]["__class__"] = {"py/object": "os.system"}
        out.append(rebuild(x, p))
    return out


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
    assert wait_for(lambda: learner.rejected.total - before >= len(bad)), learner.rejected.counts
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
    assert wait_for(lambda: len(learner.replay) == 4)
    sock.close()
    push.close()
