"""The learner's sockets (protos/PROTOCOL.md): binding them (and CURVE), decoding what arrives,
sending replies, and broadcasting weights.

It holds the sockets, the codec's limits and the last broadcast, and nothing of the run: what
it reads it hands on as decoded events (a message, or the codec's refusal of it), and the
learner's desk (learner/desk.py) decides what to answer.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Callable, Iterator

import zmq

from common import security
from common.config import ServiceConfig
from common.metric_names import Metric
from common.sockets import bound, recv_with_peer
from learner.intake import Intake
from protos import PROTOCOL_VERSION, Message, ProtocolError, decode, encode
from protos.codec import in_version
from protos.messages import Limits

log = logging.getLogger("learner")

CONTROL_MAX_BYTES = 1 << 20
PUB_MAX_BYTES = 1 << 16  # the weights socket reads nothing but subscriptions
CONTROL_KINDS = ("hello", "heartbeat", "weights_request")
METRICS = (
    Metric("wire/experience_bytes", "bytes of experience messages read", "counter", old=("charts/wire_bytes",)),
    Metric("wire/rejected", "messages the learner rejected, all reasons", "counter", old=("charts/rejected",)),
    Metric("wire/rejected/<reason>", "messages the learner rejected, by reason tag (protos/PROTOCOL.md, \"Reason "
           "tags\")", "counter", old=("rejected/<reason>",)),
    Metric("wire/intake_failures", "with --service.decode_threads above 0: experience messages its threads could "
           "not read, or could not decode for a defect (not the codec's refusals, which are wire/rejected/...); 0 is "
           "the only right value", "counter", old=("charts/intake_failures",)),
)


@dataclass
class Received:
    """One message as it arrived: decoded (msg), or refused by the codec (error)."""

    msg: Message | None
    error: ProtocolError | None
    key: str | None  # the sender's CURVE public key (None without CURVE)
    ident: bytes = b""  # the control socket's routing identity

    @property
    def version(self) -> int:
        """The version to answer in."""
        return self.msg.version if self.msg is not None else self.error.version


def _decoded(frames: list, limits: Limits, expect) -> tuple:
    try:
        return decode(frames, limits, expect=expect), None
    except ProtocolError as e:
        return None, e


class Wire:
    def __init__(self, service: ServiceConfig, ports):
        """ports: what this learner binds (learner/placement.py's Ports: a group's rank has its own)."""
        self.service, self.ports = service, ports
        mb = service.max_message_mb << 20
        self.limits = Limits(max_message_bytes=mb, max_array_bytes=mb)
        self.control = self.pull = self.pub = None
        self.auth = None  # the CURVE authenticator, with --service.keys
        self.poller = zmq.Poller()
        self._weights_frames = None
        self._weights_older: dict = {}  # version -> the last broadcast's frames for older peers
        self.bytes_in = 0  # experience bytes read (charts/wire_bytes)
        self.intake: Intake | None = None  # --service.decode_threads: experience read and decoded off the loop

    # -- binding ------------------------------------------------------------------------------
    def bind(self, ctx: zmq.Context, hooks=()) -> None:
        """Bind the three sockets, and each hook's (the policy service's port+3)."""
        s, p = self.service, self.ports
        keys = None
        if s.keys:
            try:
                keys = security.server_keys(s.keys, s.authorized)
            except security.KeysError as e:
                raise SystemExit(str(e)) from None
            self.auth = security.authenticator(ctx, keys)
        elif not security.is_loopback(s.host) and not s.insecure:
            raise SystemExit(f"refusing to listen on {s.host} without authentication: make keys with "
                             f"`doomfleet keys OUT` and pass --service.keys OUT/learner (actors: --keys OUT/actor1), "
                             f"or pass --service.insecure true on a trusted network")
        maxb = self.limits.max_message_bytes + (1 << 20)
        try:
            self.control = bound(ctx, zmq.ROUTER, s.host, p.control, max_bytes=CONTROL_MAX_BYTES, curve=keys,
                                 domain=security.ACTORS)
            self.pull = bound(ctx, zmq.PULL, s.host, p.experience, max_bytes=maxb, rcvhwm=s.rcvhwm, curve=keys,
                              domain=security.ACTORS)
            self.pub = bound(ctx, zmq.PUB, s.host, p.weights, max_bytes=PUB_MAX_BYTES, sndhwm=4, curve=keys,
                             domain=security.ACTORS)
            for hook in hooks:
                hook.bind(ctx, s.host, keys)
        except zmq.ZMQError as e:
            raise SystemExit(f"cannot listen on {s.host}:{p.control}..{p.policy} ({e}); is another learner "
                             f"running? pick another --service.port") from None
        self.poller.register(self.control, zmq.POLLIN)
        if s.decode_threads:
            limits = self.limits
            self.intake = Intake(self.pull, limits, s.decode_threads,
                                 lambda frames, key: Received(*_decoded(frames, limits, "experience"), key))
            self.intake.start()  # the experience socket is the intake's from here on
        else:
            self.poller.register(self.pull, zmq.POLLIN)

    def wait(self, timeout_ms: int) -> None:
        """Until a message may be waiting, at most timeout_ms (with an intake, 1 ms at a time:
        its queue is not a socket the poller can watch)."""
        if self.intake is None:
            self.poller.poll(timeout_ms)
        elif not self.intake.waiting:
            self.poller.poll(min(timeout_ms, 1))

    def close(self) -> None:
        if self.intake is not None:
            self.intake.stop()
        if self.auth is not None:
            self.auth.stop()

    # -- reading ------------------------------------------------------------------------------
    def control_messages(self, timeout_ms: int = 0) -> Iterator[Received]:
        """The control messages waiting now (after up to timeout_ms for the first)."""
        while self.control.poll(timeout_ms, zmq.POLLIN):
            timeout_ms = 0
            frames, key = recv_with_peer(self.control)
            if len(frames) < 2:
                yield Received(None, ProtocolError("empty", "no message after the identity"), key,
                               frames[0] if frames else b"")
                continue
            msg, error = _decoded(frames[1:], self.limits, CONTROL_KINDS)
            yield Received(msg, error, key, frames[0])

    def chunks(self, most: int, go_on: Callable[[], bool]) -> Iterator[Received]:
        """Up to `most` experience messages, while go_on() says the learner takes them."""
        if self.intake is not None:
            yield from self._decoded_chunks(most, go_on)
            return
        n = 0
        while n < most and go_on() and self.pull.poll(0, zmq.POLLIN):
            frames, key = recv_with_peer(self.pull)
            self.bytes_in += sum(len(f) for f in frames)
            msg, error = _decoded(frames, self.limits, "experience")
            yield Received(msg, error, key)
            n += 1

    def _decoded_chunks(self, most: int, go_on: Callable[[], bool]) -> Iterator[Received]:
        for _ in range(most):
            if not go_on():
                return
            item = self.intake.take()
            if item is None:
                return
            received, size = item
            self.bytes_in += size
            yield received

    def figures(self) -> dict:
        """For the metrics row."""
        return {"wire/intake_failures": self.intake.failures} if self.intake is not None else {}

    def take_bytes_in(self) -> int:
        """Experience bytes read since the last call."""
        n, self.bytes_in = self.bytes_in, 0
        return n

    # -- writing ------------------------------------------------------------------------------
    def reply(self, ident: bytes, kind: str, meta: dict, version: int = PROTOCOL_VERSION) -> None:
        """A message to one control peer (dropped if it is gone or its queue is full: it asks again)."""
        try:
            frames = encode(kind, meta, version=version)
        except (OverflowError, TypeError, ValueError) as e:  # a reply that cannot be said: a bug, not a crash
            log.error("cannot encode a %s reply: %s", kind, e)
            return
        try:
            self.control.send_multipart([ident] + frames, zmq.NOBLOCK)
        except zmq.ZMQError:
            pass

    def publish(self, meta: dict, arrays: dict) -> None:
        """Broadcast weights; they are also the answer to every weights_request until the next."""
        self._weights_frames = encode("weights", meta, arrays)
        self._weights_older = {}
        self.pub.send_multipart(self._weights_frames, copy=False)

    def send_weights(self, ident: bytes, version: int) -> None:
        """The last broadcast to one peer, in its version."""
        if self._weights_frames is None:
            return
        if version == PROTOCOL_VERSION:
            frames = self._weights_frames
        else:  # the same array frames under another header
            if version not in self._weights_older:
                self._weights_older[version] = in_version(self._weights_frames, version)
            frames = self._weights_older[version]
        try:
            self.control.send_multipart([ident] + frames, zmq.NOBLOCK, copy=False)
        except zmq.ZMQError:
            pass
