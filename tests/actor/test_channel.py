"""The actor's control channel under CURVE: a key the learner does not list is refused in the
handshake, which the actor logs with what to do; and once the key is listed and the learner
restarted, the same actor process gets in with nothing else done (libzmq never retries a
refused handshake on its own, so the channel connects afresh)."""
import logging
import os
import shutil
import threading

import zmq
from conftest import wait_until

from actor.channel import Channel
from common.logs import Rejections
from common.security import authenticator, client_keys, make_keys, server_keys
from common.sockets import bound
from protos import decode, encode


def serve(port: int, keys_dir: str):
    """A learner's control socket as a learner sets it up (CURVE, its ZAP handler reading
    authorized/ now): (context, authenticator, ROUTER)."""
    ctx = zmq.Context()
    keys = server_keys(f"{keys_dir}/learner")
    auth = authenticator(ctx, keys)
    return ctx, auth, bound(ctx, zmq.ROUTER, "127.0.0.1", port, max_bytes=1 << 20, curve=keys)


def test_a_refused_key_is_logged_and_gets_in_once_listed_and_the_learner_restarted(tmp_path, base_port, caplog):
    keys = str(tmp_path / "keys")
    make_keys(keys, actors=2, clients=0)
    held = tmp_path / "actor2.key"  # actor2's public key, not (yet) listed
    shutil.move(f"{keys}/learner/authorized/actor2.key", held)
    ctx, auth, router = serve(base_port, keys)
    actor_ctx, stop, joined = zmq.Context(), threading.Event(), {}
    channel = Channel(actor_ctx, f"tcp://127.0.0.1:{base_port}", "127.0.0.1", "actor-2",
                      client_keys(f"{keys}/actor2"), Rejections(logging.getLogger("actor"), "message"), lambda: 0)
    caplog.set_level(logging.INFO, logger="actor")
    t = threading.Thread(target=lambda: joined.update(channel.join(stop.is_set, lambda: None)), daemon=True)
    try:
        t.start()
        wait_until(lambda: "refused this actor's key" in caplog.text, 30, "the refusal to be logged")
        assert "add the actor's public key" in caplog.text
        assert not router.poll(0)  # nothing of the refused actor got through
        # the operator lists the key and restarts the learner
        auth.stop()
        ctx.destroy(linger=0)
        shutil.move(held, f"{keys}/learner/authorized/actor2.key")
        ctx, auth, router = serve(base_port, keys)
        assert router.poll(30_000), "the actor never tried again"
        ident, *body = router.recv_multipart()
        hello = decode(body, expect=("hello",))
        assert hello.meta["actor_id"] == "actor-2" and ident == b"actor-2"
        router.send_multipart([ident] + encode("welcome", {
            "actor_id": "actor-2", "run_id": "r", "algo": "dqn", "settings": {}, "net": {}, "version": 0,
            "ports": {"experience": base_port + 1, "weights": base_port + 2}}))
        t.join(30)
        assert joined.get("run_id") == "r", joined
    finally:
        stop.set()
        t.join(10)
        channel.sock.close(linger=0)
        actor_ctx.destroy(linger=0)
        auth.stop()
        ctx.destroy(linger=0)
    assert os.path.isfile(f"{keys}/learner/authorized/actor2.key")
