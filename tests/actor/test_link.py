"""The actor's link while its learner is away and when it comes back: nothing queues for an
absent learner (ZMQ_IMMEDIATE), a burst of `registered: false` replies brings one hello per
back-off, and credits are absolute grants that a repeated or stale message cannot inflate."""
import types

import zmq
from conftest import wait_until

from actor.link import Link
from protos import decode, encode


def status(registered: bool, upto: int = 0) -> list:
    return encode("status", {"registered": registered, "version": 0, "epsilon": 1.0, "global_frames": 0,
                             "stop": False, "credit_upto": upto})


def drain(sock, ms: int = 300) -> list:
    out = []
    while sock.poll(ms):
        out.append(decode(sock.recv_multipart()[1:]))
    return out


def test_an_absent_learner_gets_no_backlog_and_a_burst_of_status_one_hello(base_port):
    # the learner's address is known before anything listens there, so the port is the fixture's
    # (held for the test, never listening) rather than one a bind picks
    ctx = zmq.Context()
    try:
        link = Link(ctx, f"tcp://127.0.0.1:{base_port}", "127.0.0.1", "actor-x")
        link.policy = types.SimpleNamespace(epsilon=1.0, version=-1, net_desc={})
        link.counters = lambda: {"frames": 0, "episodes": 0}
        link.poller.register(link.control, zmq.POLLIN)  # as connect() does after the handshake
        for _ in range(5):  # heartbeats while nothing listens: dropped, not queued
            link._last_beat = 0.0
            link.service()
        assert link.dropped == 5
        router = ctx.socket(zmq.ROUTER)
        router.setsockopt(zmq.LINGER, 0)
        router.bind(f"tcp://127.0.0.1:{base_port}")
        wait_until(lambda: link.control.poll(0, zmq.POLLOUT), 10, "the link to connect", every=0.02)
        assert drain(router) == [], "heartbeats of the learner's absence arrived on reconnect"
        link.channel._last_hello = 0.0
        words = []
        link.on_word = lambda: words.append(1)  # called on each message from the learner it reads
        for _ in range(11):  # a burst of `registered: false`
            router.send_multipart([b"actor-x"] + status(False))
        # every reply read: any hello they bring has been sent
        wait_until(lambda: link.service(timeout_ms=20) or len(words) == 11, 10, "the link to read the 11 replies",
                   every=0)
        hellos = [m for m in drain(router) if m.kind == "hello"]
        assert len(hellos) == 1 and hellos[0].meta["next_chunk"] == 0
        # grants are absolute: the newest stands, repeated or not
        router.send_multipart([b"actor-x"] + encode("credit", {"upto": 4}))
        router.send_multipart([b"actor-x"] + encode("credit", {"upto": 4}))
        router.send_multipart([b"actor-x"] + status(True, 5))
        wait_until(lambda: link.service(timeout_ms=20) or len(words) == 14, 10, "the link to read the grants",
                   every=0)
        assert link.credit_upto == 5
    finally:
        ctx.destroy(linger=0)



def test_a_learner_resumed_with_other_actor_settings_restarts_the_actor(base_port):
    """A welcome after the first: the same run with the same settings carries on (a new episode),
    also with another seed for it (a learner started again gives new ones: the games play on);
    with other settings (here 4 games per actor instead of 1) the actor restarts to take them."""
    from actor.exits import NEW_RUN_EXIT
    from protos.settings import ActorSettings

    held = ActorSettings(env={"scenario": "basic"}, steps_per_message=8, send_window=2, seed=1, game_timeout_s=30.0,
                         actor_seed=5)
    ctx = zmq.Context()
    try:
        for settings, restarts in ((held, False), (ActorSettings(**{**held.__dict__, "actor_seed": 6}), False),
                                   (ActorSettings(**{**held.__dict__, "games": 4}), True)):
            link = Link(ctx, f"tcp://127.0.0.1:{base_port}", "127.0.0.1", "actor-x")
            link.policy = types.SimpleNamespace(epsilon=1.0, version=3, net_desc={})
            link.run_id, link.settings = "run-1", held
            link._rejoin({"run_id": "run-1", "version": 3, "credit_upto": 7, "settings": settings.to_wire()})
            assert link.stopping is restarts and (link.exit_code == NEW_RUN_EXIT) is restarts
            assert link.abandon_episode is not restarts
    finally:
        ctx.destroy(linger=0)
