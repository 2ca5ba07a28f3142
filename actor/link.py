"""An actor's link to its learner (protos/PROTOCOL.md): the handshake and its welcome, the
control channel (heartbeats, status, weight snapshots), the weights subscription, and sending
experience under credit-based flow control.

Everything the learner sends is untrusted: a message that does not decode, weights for another
network or holding NaN are rejected, counted (reported in heartbeats) and never used.
"""
from __future__ import annotations

import dataclasses
import logging
import os
import socket
import time

import zmq

from actor.exits import NEW_RUN_EXIT
from common.config import EnvConfig, from_known_fields
from common.logs import Rejections
from common.networks import check_description
from common.sockets import connected, parse_address, recv_frames
from protos import ProtocolError, decode, encode
from protos.settings import ActorSettings, read_settings

log = logging.getLogger("actor")

HEARTBEAT_S = 1.0
STALE_WEIGHTS_S = 1.0  # ask for a snapshot when a newer version was announced this long ago
MOVE_BACK_S = 60.0  # a rank it was redirected to that has not welcomed it by then: back to the address it was given
HELLO_BACKOFF_S = 2.0  # at most one hello this often: each welcome re-grants credit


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


REFUSALS_SEEN = {  # what each failed handshake means, and what to do
    zmq.EVENT_HANDSHAKE_FAILED_AUTH: "authentication failed: its authorized keys do not list this actor's key; add the "
                                     "actor's public key (OUT/learner/authorized/actorN.key) to the learner's and restart it",
    zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL: "the security handshake failed: does the learner run with --service.keys, "
                                         "and does --keys hold this learner's public key (learner.key)?"}
REFUSALS = zmq.EVENT_HANDSHAKE_FAILED_AUTH | zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL
UNANSWERED = (" no answer yet: is it up, and does --keys hold this learner's public key (learner.key)? "
              "CURVE does not answer a key made for another learner")


class Link:
    def __init__(self, ctx: zmq.Context, address: str, host: str, actor_id: str, keys=None):
        self.ctx, self.address, self.host, self.actor_id, self.keys = ctx, address, host, actor_id, keys
        self.moved = False  # a learner group's rank 0 placed it at another rank (one move a life)
        self.moved_at, self.origin = None, None  # when it moved, before it was welcomed there; (address, host) before
        self._open_control()
        self._refusal_logged = -30.0
        self.weights = self.push = None
        self.poller = zmq.Poller()
        self.policy = None
        self.stopping = False
        self.abandon_episode = False  # the learner restarted: it never saw this episode's start
        self.exit_code = 0
        self.dropped = 0
        self.blocked_s = 0.0  # time spent waiting for the learner's credit (a slow learner)
        self.rejected = Rejections(log, "message")
        self.refused = Rejections(log, "chunk (the learner's error)")  # what the learner said of our chunks
        self.latest_version = 0
        self.run_id = self.algo = self.settings = None
        self.next_chunk = 0  # the number of the next experience chunk (0, 1, 2, ... for this process)
        self.credit_upto = 0  # chunks numbered below this may be sent (the learner's newest grant)
        self._announced_at = None
        self._last_request = self._last_beat = self._last_hello = 0.0
        self.counters = lambda: {}  # frames, episodes, restarts: the actor's own, for heartbeats
        self.on_word = lambda: None  # called on each message from the learner that decodes

    def _open_control(self, address: str | None = None) -> None:
        # immediate: nothing queues for a learner that is away (heartbeats and hellos would all
        # arrive at once when it came back)
        control = connected(self.ctx, zmq.DEALER, address or self.address, identity=self.actor_id.encode(),
                            sndhwm=16, rcvhwm=64, curve=self.keys, immediate=True)
        self.control = control
        # with keys, the handshake's failures are the one sign of a key the learner does not list
        # (CURVE answers an unlisted peer with nothing at all)
        self._handshakes = self.control.get_monitor_socket(REFUSALS) if self.keys is not None else None

    def _move(self, address) -> bool:
        """Follow a welcome's redirect (a learner group's rank 0 balancing its ranks): join the
        rank at `address` instead, once. False, and it stays, for an address it cannot use
        (not tcp://HOST:PORT, or one ZeroMQ refuses)."""
        try:
            host, _ = parse_address(address if isinstance(address, str) else "")
        except ValueError as e:
            self.rejected("bad_field", f"a redirect this actor cannot follow ({e}); it stays", "learner")
            return False
        old, old_handshakes = self.control, self._handshakes
        try:
            self._open_control(address)
        except zmq.ZMQError as e:
            self.control, self._handshakes = old, old_handshakes
            self.rejected("bad_field", f"a redirect to {address!r} this actor cannot connect to ({e}); it stays",
                          "learner")
            return False
        log.info("the learner group placed this actor at %s", address)
        if old_handshakes is not None:
            old.disable_monitor()
            old_handshakes.close(linger=0)
        old.close(linger=0)
        self.origin = self.origin or (self.address, self.host)
        self.address, self.host, self.moved, self.moved_at = address, host, True, time.monotonic()
        self._last_hello = 0.0
        return True

    def _move_back(self) -> None:
        """A rank it was placed at that never answered (MOVE_BACK_S): back to the address it was
        given, which serves it (it follows no redirect again)."""
        log.warning("the rank at %s never answered in %.0f s; back to %s", self.address, MOVE_BACK_S, self.origin[0])
        self._stop_watching_handshakes()
        self.control.close(linger=0)
        (self.address, self.host), self.moved_at = self.origin, None
        self._open_control()
        self._last_hello = 0.0

    # -- joining ------------------------------------------------------------------------------
    def _send_control(self, kind: str, meta: dict) -> None:
        try:
            self.control.send_multipart(encode(kind, meta), zmq.NOBLOCK)
        except zmq.Again:
            self.dropped += 1  # the learner is away; heartbeats are not worth queueing

    def _hello(self) -> None:
        self._last_hello = time.monotonic()
        self._send_control("hello", {"actor_id": self.actor_id, "host": socket.gethostname(),
                                     "pid": os.getpid(), "role": "actor", "next_chunk": self.next_chunk})

    def handshake(self) -> dict:
        """Wait for the learner's welcome (SystemExit if it refuses us, or we are stopped)."""
        waited, t0 = 0, time.monotonic()
        while not self.stopping:
            if self.control.poll(2000, zmq.POLLOUT):  # connected (immediate: a hello sent before is dropped)
                self._hello()
            frames = recv_frames(self.control, timeout_ms=2000)
            if frames is not None:
                try:
                    msg = decode(frames, expect=("welcome", "error"))
                except ProtocolError as e:
                    self.rejected(e.reason, str(e), "learner")
                    continue
                self.on_word()
                if msg.kind == "error":
                    raise SystemExit(f"learner refused this actor: {msg.meta['reason']}: {msg.meta['detail']}")
                if msg.kind == "welcome" and msg.meta.get("redirect") and not self.moved and \
                        self._move(msg.meta["redirect"]):
                    continue  # the hello goes to the rank it was placed at
                self._stop_watching_handshakes()
                self.moved_at = None
                return msg.meta
            self._check_refusal()
            if self.moved_at is not None and time.monotonic() - self.moved_at > MOVE_BACK_S:
                self._move_back()
            waited += 1
            if waited % 5 == 1:
                log.info("waiting for the learner at %s (%.0f s) ...%s", self.address, time.monotonic() - t0,
                         UNANSWERED if self.keys is not None and waited > 5 else "")
        raise SystemExit(0)

    def _stop_watching_handshakes(self) -> None:
        """In: the monitor goes (libzmq blocks on a full monitor socket that nobody reads)."""
        if self._handshakes is not None:
            self.control.disable_monitor()
            self._handshakes.close(linger=0)
            self._handshakes = None

    def _check_refusal(self) -> None:
        """Log an error, with what to do, when the learner's CURVE handshake refused this actor's
        key (at most every 30 s). The socket goes on trying: once the learner lists the key and
        restarts, the actor gets in with nothing else done."""
        from zmq.utils.monitor import recv_monitor_message

        while self._handshakes is not None and self._handshakes.poll(0):
            event = recv_monitor_message(self._handshakes)["event"]
            if event in REFUSALS_SEEN and time.monotonic() - self._refusal_logged >= 30:
                self._refusal_logged = time.monotonic()
                log.error("the learner at %s refused this actor's key (%s)", self.address, REFUSALS_SEEN[event])

    def connect(self, welcome: dict, settings: ActorSettings, ports: dict, policy) -> None:
        self.algo, self.run_id, self.policy, self.settings = welcome["algo"], welcome["run_id"], policy, settings
        self.credit_upto = welcome.get("credit_upto", self.next_chunk + settings.send_window)
        self.weights = connected(self.ctx, zmq.SUB, f"tcp://{self.host}:{ports['weights']}", rcvhwm=4,
                                 max_bytes=256 << 20, curve=self.keys)
        self.weights.setsockopt(zmq.SUBSCRIBE, b"")
        self.push = connected(self.ctx, zmq.PUSH, f"tcp://{self.host}:{ports['experience']}", sndhwm=2,
                              curve=self.keys, immediate=True)
        self.poller.register(self.control, zmq.POLLIN)
        self.poller.register(self.weights, zmq.POLLIN)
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
            self.credit_upto = msg.meta["upto"]  # absolute: the newest grant stands
        elif msg.kind == "error":
            m = msg.meta
            self.refused(m["reason"], f"{m['detail']} (chunk {m.get('chunk')}, episode {m.get('episode_id')}, "
                         f"seq {m.get('seq')})", "learner")
        elif msg.kind == "welcome":
            self._rejoin(msg.meta)
        elif msg.kind == "status":
            m = msg.meta
            self.policy.epsilon = float(m["epsilon"])
            if m["stop"]:
                log.info("learner says the run is over")
                self.stopping = True
            if m["registered"]:
                self.credit_upto = m["credit_upto"]  # repairs a credit lost on the way
            elif time.monotonic() - self._last_hello > HELLO_BACKOFF_S:
                self._hello()  # the learner restarted and does not know us: introduce ourselves again
            if m["version"] > self.latest_version:
                self.latest_version = m["version"]
        elif msg.kind == "weights":
            self._load_weights(msg)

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
        self.credit_upto = welcome.get("credit_upto", self.credit_upto)  # the learner's grant, afresh
        self.abandon_episode = True  # it never saw this episode's start: begin a new one
        if welcome["version"] < self.policy.version:
            # Resumed from a checkpoint older than the weights we hold: take its weights.
            log.info("learner resumed at weights v%d (we hold v%d)", welcome["version"], self.policy.version)
            self.policy.version = -1
        self.latest_version = welcome["version"]
        self.request_weights()

    def _load_weights(self, msg) -> None:
        m = msg.meta
        if m["net"] != self.policy.net_desc:
            self.rejected("wrong_network", f"weights for {m['net']}", "learner")
            return
        self.policy.epsilon = float(m["epsilon"])
        self.latest_version = max(self.latest_version, m["version"])
        if m["version"] <= self.policy.version:
            return
        try:
            self.policy.load(m["version"], msg.arrays)
        except ValueError as e:
            self.rejected("bad_weights", str(e), "learner")

    def service(self, timeout_ms: int = 0) -> None:
        """Drain the control and weights sockets; ask for a snapshot if ours are stale."""
        events = dict(self.poller.poll(timeout_ms))
        if self.control in events:
            while self.control.poll(0, zmq.POLLIN):
                self._handle(self.control.recv_multipart())
        if self.weights in events:
            newest = None
            while self.weights.poll(0, zmq.POLLIN):
                newest = self.weights.recv_multipart()  # only the newest broadcast matters
            if newest is not None:
                self._handle(newest)
        now = time.monotonic()
        if self.latest_version > self.policy.version:
            self._announced_at = self._announced_at or now
            if now - self._announced_at > STALE_WEIGHTS_S and now - self._last_request > STALE_WEIGHTS_S:
                self.request_weights()
        else:
            self._announced_at = None
        if now - self._last_beat > HEARTBEAT_S:
            self._last_beat = now
            self._send_control("heartbeat", {
                "actor_id": self.actor_id, **self.counters(), "version": max(self.policy.version, 0),
                "dropped": self.dropped, "blocked_s": round(self.blocked_s, 3), "rejected": self.rejected.total})

    def request_weights(self) -> None:
        self._last_request = time.monotonic()
        self._send_control("weights_request", {"actor_id": self.actor_id, "have_version": max(self.policy.version, 0)})

    # -- experience -------------------------------------------------------------------------
    def send(self, meta: dict, arrays: dict, before_send=None) -> None:
        """Number and send one chunk. Wait for credit (the learner grants chunks numbered below
        `credit_upto`, send_window beyond the last it read), then for room in the socket's
        queue; meanwhile keep serving the control and weights sockets so heartbeats and new
        weights still flow. At most `send_window` chunks are ever on their way to the learner,
        so the data it reads is fresh."""
        waited = time.monotonic()
        while self.next_chunk >= self.credit_upto and not self.stopping:
            self.service(timeout_ms=20)
        self.blocked_s += time.monotonic() - waited
        if self.stopping:
            self.dropped += 1
            return
        frames = encode("experience", {**meta, "chunk": self.next_chunk}, arrays)
        if before_send is not None:
            before_send()
        while not self.stopping:
            try:
                self.push.send_multipart(frames, zmq.NOBLOCK, copy=False)
                self.next_chunk += 1
                return
            except zmq.Again:  # the learner is away (immediate: nothing queues for it)
                self.service(timeout_ms=50)
        self.dropped += 1
