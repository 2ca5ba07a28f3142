"""An actor's link to its learner (protos/PROTOCOL.md): the handshake and its welcome, the
control channel (heartbeats, status, weight snapshots), the weights subscription, and sending
experience under credit-based flow control.

Everything the learner sends is untrusted: a message that does not decode, weights for another
network or holding NaN are rejected, counted (reported in heartbeats) and never used.

The link composes parts that each keep their own state: the control channel (actor/channel.py:
the socket and where it points, hellos, the wait for a welcome, redirects, the CURVE handshake
watch), the experience going out (actor/outbox.py: chunk numbers, the credit window) and the
weights subscription (actor/subscription.py). It keeps what the learner's messages mean for the
actor (a new run, a restarted learner, the end of the run) and the heartbeats.
"""
from __future__ import annotations

import dataclasses
import logging
import time

import zmq

from actor.channel import Channel
from actor.exits import NEW_RUN_EXIT
from actor.outbox import Outbox
from actor.subscription import Subscription
from common.config import EnvConfig, from_known_fields
from common.logs import Rejections
from common.networks import check_description
from protos import ProtocolError, decode
from protos.settings import ActorSettings, read_settings

log = logging.getLogger("actor")

HEARTBEAT_S = 1.0


def read_welcome(welcome: dict) -> tuple[EnvConfig, ActorSettings, dict, dict]:
    """The game settings, actor settings, network description and ports of a welcome, checked
    before use (ValueError, ConfigError or ProtocolError). Fields this actor does not know are
    ignored, with a note in its log."""
    settings, ignored = read_settings(welcome["settings"])
    env, ignored_env = from_known_fields(EnvConfig, settings.env, "settings.env.")
    if ignored or ignored_env:
        log.info("the learner's welcome has settings this actor does not know (ignored): %s",
                 ", ".join(ignored + [f"env.{k}" for k in ignored_env]))
    net = check_description(dict(welcome["net"]))
    ports = {k: welcome["ports"][k] for k in ("experience", "weights")}
    if not all(type(p) is int and 0 < p < 65536 for p in ports.values()):
        raise ValueError(f"bad ports {ports}")
    return env, settings, net, ports


class Link:
    def __init__(self, ctx: zmq.Context, address: str, host: str, actor_id: str, keys=None):
        self.ctx, self.actor_id, self.keys = ctx, actor_id, keys
        self.rejected = Rejections(log, "message")
        self.outbox = Outbox(lambda: self.stopping, lambda ms: self.service(timeout_ms=ms))
        self.channel = Channel(ctx, address, host, actor_id, keys, self.rejected, lambda: self.outbox.next_chunk)
        self.subscription = Subscription(actor_id, self.channel.send, self.rejected)
        self.poller = zmq.Poller()
        self.stopping = False
        self.abandon_episode = False  # the learner restarted: it never saw this episode's start
        self.exit_code = 0
        self.run_id = self.algo = self.settings = None
        self._last_beat = 0.0
        self.counters = lambda: {}  # frames, episodes, restarts: the actor's own, for heartbeats
        self.on_word = lambda: None  # called on each message from the learner that decodes
        self.on_beat = lambda beat: None  # called with each heartbeat's figures (the supervisor's /metrics)

    control = property(lambda self: self.channel.sock)  # the control socket (it changes when a redirect is followed)
    credit_upto = property(lambda self: self.outbox.credit_upto)
    dropped = property(lambda self: self.channel.dropped + self.outbox.dropped)  # messages and chunks that never went
    policy = property(lambda self: self.subscription.policy,  # the actor's (actor/policy.py), once connected
                      lambda self, policy: setattr(self.subscription, "policy", policy))

    def handshake(self) -> dict:
        """Wait for the learner's welcome (SystemExit if it refuses us, or we are stopped)."""
        return self.channel.join(lambda: self.stopping, lambda: self.on_word())

    def connect(self, welcome: dict, settings: ActorSettings, ports: dict, policy) -> None:
        self.algo, self.run_id, self.policy, self.settings = welcome["algo"], welcome["run_id"], policy, settings
        self.outbox.grant(welcome.get("credit_upto", self.outbox.next_chunk + settings.send_window))
        host = self.channel.host
        self.subscription.open(self.ctx, f"tcp://{host}:{ports['weights']}", self.keys)
        self.outbox.open(self.ctx, f"tcp://{host}:{ports['experience']}", self.keys)
        self.poller.register(self.channel.sock, zmq.POLLIN)
        self.poller.register(self.subscription.sock, zmq.POLLIN)
        self.request_weights()

    # -- what the learner says ----------------------------------------------------------------
    def _handle(self, frames) -> None:
        try:
            msg = decode(frames, expect=("status", "weights", "welcome", "error", "credit"))
        except ProtocolError as e:
            self.rejected(e.reason, str(e), "learner")
            return
        self.on_word()
        if msg.kind == "credit":
            self.outbox.grant(msg.meta["upto"])
        elif msg.kind == "error":
            self.outbox.refusal(msg.meta)
        elif msg.kind == "welcome":
            self._rejoin(msg.meta)
        elif msg.kind == "status":
            self._status(msg.meta)
        elif msg.kind == "weights":
            self.subscription.load(msg)

    def _status(self, m: dict) -> None:
        self.policy.epsilon = float(m["epsilon"])
        if m["stop"]:
            log.info("learner says the run is over")
            self.stopping = True
        if m["registered"]:
            self.outbox.grant(m["credit_upto"])  # repairs a credit lost on the way
        else:
            self.channel.hello_again()  # the learner restarted and does not know us
        self.subscription.announced(m["version"])

    def _rejoin(self, welcome: dict) -> None:
        """A welcome after the first: the learner restarted (and we re-registered)."""
        if welcome["run_id"] != self.run_id:
            log.warning("the learner now serves run %s (was %s): restarting this actor", welcome["run_id"], self.run_id)
            self.exit_code, self.stopping = NEW_RUN_EXIT, True
            return
        try:  # (the seed it was given, by a learner started again, is not a setting to restart for: its games play on)
            now = read_settings(welcome["settings"])[0]
            same = dataclasses.replace(now, actor_seed=self.settings.actor_seed) == self.settings
        except (ProtocolError, KeyError, TypeError):
            same = False
        if not same:  # resumed with other settings (say, --run.games_per_actor): take them afresh
            log.warning("the learner resumed run %s with other actor settings: restarting this actor", self.run_id)
            self.exit_code, self.stopping = NEW_RUN_EXIT, True
            return
        self.outbox.grant(welcome.get("credit_upto", self.outbox.credit_upto))  # the learner's grant, afresh
        self.abandon_episode = True  # it never saw this episode's start: begin a new one
        self.subscription.resumed_at(welcome["version"])

    def service(self, timeout_ms: int = 0) -> None:
        """Drain the control and weights sockets; ask for a snapshot if ours are stale."""
        events = dict(self.poller.poll(timeout_ms))
        if self.channel.sock in events:
            while self.channel.sock.poll(0, zmq.POLLIN):
                self._handle(self.channel.sock.recv_multipart())
        if self.subscription.sock in events:
            newest = self.subscription.newest()  # only the newest broadcast matters
            if newest is not None:
                self._handle(newest)
        now = time.monotonic()
        self.subscription.check_stale(now)
        if now - self._last_beat > HEARTBEAT_S:
            self._last_beat = now
            beat = {"actor_id": self.actor_id, **self.counters(), "version": max(self.policy.version, 0),
                    "dropped": self.dropped, "blocked_s": round(self.outbox.blocked_s, 3),
                    "rejected": self.rejected.total}
            self.channel.send("heartbeat", beat)
            self.on_beat(beat)  # the same figures for the supervisor's /metrics

    def request_weights(self) -> None:
        self.subscription.request()

    def send(self, meta: dict, arrays: dict, before_send=None) -> None:
        """Number and send one chunk under the learner's credit (actor/outbox.py)."""
        self.outbox.send(meta, arrays, before_send)
