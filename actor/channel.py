"""An actor's control channel to its learner (protos/PROTOCOL.md): the DEALER socket and the
address it points at, the hellos (at most one per back-off once joined) and the wait for the
learner's welcome, a learner group's redirect (followed once; back to the given address when the
rank it names never answers) and, with CURVE keys, the watch on the security handshake that
tells a key the learner does not list from a learner that is away. Nothing queues for an absent
learner (ZMQ_IMMEDIATE): a message that cannot go now is dropped and counted.
"""
from __future__ import annotations

import logging
import os
import socket
import time
from typing import Callable

import zmq

from common.logs import Rejections
from common.sockets import connect, parse_address, prepared, recv_frames
from protos import ProtocolError, decode, encode

log = logging.getLogger("actor")

MOVE_BACK_S = 60.0  # a rank it was redirected to that has not welcomed it by then: back to the address it was given
REFUSED_RETRY_S = 5.0  # a refused handshake is tried again this long after, on a new socket
HELLO_BACKOFF_S = 2.0  # at most one hello this often: each welcome re-grants credit

REFUSALS_SEEN = {  # what each failed handshake means, and what to do
    zmq.EVENT_HANDSHAKE_FAILED_AUTH: "authentication failed: its authorized keys do not list this actor's key; add the "
                                     "actor's public key (OUT/learner/authorized/actorN.key) to the learner's and restart it",
    zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL: "the security handshake failed: does the learner run with --service.keys, "
                                         "and does --keys hold this learner's public key (learner.key)?"}
REFUSALS = zmq.EVENT_HANDSHAKE_FAILED_AUTH | zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL
UNANSWERED = (" no answer yet: is it up, and does --keys hold this learner's public key (learner.key)? "
              "CURVE does not answer a key made for another learner")


class Channel:
    def __init__(self, ctx: zmq.Context, address: str, host: str, actor_id: str, keys, rejected: Rejections,
                 next_chunk: Callable[[], int]):
        """rejected: counts what the learner sends that cannot be used; next_chunk() -> the
        number of the next experience chunk (each hello says it)."""
        self.ctx, self.address, self.host, self.actor_id, self.keys = ctx, address, host, actor_id, keys
        self.rejected, self.next_chunk = rejected, next_chunk
        self.moved = False  # a learner group's rank 0 placed it at another rank (one move a life)
        self.moved_at, self.origin = None, None  # when it moved, before it was welcomed there; (address, host) before
        self.sock, self._handshakes = self._open(address)
        self._refusal_logged = -30.0
        self._refused_at = None  # when the learner last refused this actor's handshake
        self._last_hello = 0.0
        self.dropped = 0  # messages the learner was away for

    def _open(self, address: str):
        """(the socket, its handshake monitor or None)."""
        # immediate: nothing queues for a learner that is away (heartbeats and hellos would all
        # arrive at once when it came back)
        sock = prepared(self.ctx, zmq.DEALER, identity=self.actor_id.encode(), sndhwm=16, rcvhwm=64, curve=self.keys,
                        immediate=True)
        # with keys, the handshake's failures are the one sign of a key the learner does not list
        # (CURVE answers an unlisted peer with nothing at all); watched from before the connect,
        # since the first handshake may be the only one
        monitor = sock.get_monitor_socket(REFUSALS) if self.keys is not None else None
        return connect(sock, address, monitor), monitor

    def _reopen(self) -> None:
        """A socket whose handshake was refused never tries again (libzmq closes its session):
        a new one, to try the learner afresh."""
        self._stop_watching_handshakes()
        self.sock.close(linger=0)
        self.sock, self._handshakes = self._open(self.address)
        self._refused_at = None

    def send(self, kind: str, meta: dict) -> None:
        try:
            self.sock.send_multipart(encode(kind, meta), zmq.NOBLOCK)
        except zmq.Again:
            self.dropped += 1  # the learner is away; heartbeats are not worth queueing

    def hello(self) -> None:
        self._last_hello = time.monotonic()
        self.send("hello", {"actor_id": self.actor_id, "host": socket.gethostname(), "pid": os.getpid(),
                            "role": "actor", "next_chunk": self.next_chunk()})

    def hello_again(self) -> None:
        """The learner restarted and does not know us: introduce ourselves again (at most once
        per HELLO_BACKOFF_S)."""
        if time.monotonic() - self._last_hello > HELLO_BACKOFF_S:
            self.hello()

    def join(self, stopping: Callable[[], bool], on_word: Callable[[], None]) -> dict:
        """Wait for the learner's welcome (SystemExit if it refuses us, or we are stopped);
        on_word() on each message that decodes."""
        waited, t0 = 0, time.monotonic()
        while not stopping():
            if self.sock.poll(2000, zmq.POLLOUT):  # connected (immediate: a hello sent before is dropped)
                self.hello()
            frames = recv_frames(self.sock, timeout_ms=2000)
            if frames is not None:
                try:
                    msg = decode(frames, expect=("welcome", "error"))
                except ProtocolError as e:
                    self.rejected(e.reason, str(e), "learner")
                    continue
                on_word()
                if msg.kind == "error":
                    raise SystemExit(f"learner refused this actor: {msg.meta['reason']}: {msg.meta['detail']}")
                if msg.kind == "welcome" and msg.meta.get("redirect") and not self.moved and \
                        self._move(msg.meta["redirect"]):
                    continue  # the hello goes to the rank it was placed at
                self._stop_watching_handshakes()
                self.moved_at = None
                return msg.meta
            self._check_refusal()
            if self._refused_at is not None and time.monotonic() - self._refused_at >= REFUSED_RETRY_S:
                self._reopen()
            if self.moved_at is not None and time.monotonic() - self.moved_at > MOVE_BACK_S:
                self._move_back()
            waited += 1
            if waited % 5 == 1:
                log.info("waiting for the learner at %s (%.0f s) ...%s", self.address, time.monotonic() - t0,
                         UNANSWERED if self.keys is not None and waited > 5 else "")
        raise SystemExit(0)

    def _move(self, address) -> bool:
        """Follow a welcome's redirect (a learner group's rank 0 balancing its ranks): join the
        rank at `address` instead, once. False, and it stays, for an address it cannot use
        (not tcp://HOST:PORT, or one ZeroMQ refuses)."""
        try:
            host, _ = parse_address(address if isinstance(address, str) else "")
        except ValueError as e:
            self.rejected("bad_field", f"a redirect this actor cannot follow ({e}); it stays", "learner")
            return False
        old, old_handshakes = self.sock, self._handshakes
        try:
            self.sock, self._handshakes = self._open(address)
        except zmq.ZMQError as e:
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
        (self.address, self.host), self.moved_at = self.origin, None
        self._reopen()
        self._last_hello = 0.0

    def _stop_watching_handshakes(self) -> None:
        """In: the monitor goes (libzmq blocks on a full monitor socket that nobody reads)."""
        if self._handshakes is not None:
            self.sock.disable_monitor()
            self._handshakes.close(linger=0)
            self._handshakes = None

    def _check_refusal(self) -> None:
        """Log an error, with what to do, when the learner's CURVE handshake refused this actor's
        key (at most every 30 s). Every REFUSED_RETRY_S it tries again on a new socket: once the
        learner lists the key and restarts, the actor gets in with nothing else done."""
        from zmq.utils.monitor import recv_monitor_message

        while self._handshakes is not None and self._handshakes.poll(0):
            event = recv_monitor_message(self._handshakes)["event"]
            if event not in REFUSALS_SEEN:
                continue
            self._refused_at = time.monotonic()
            if self._refused_at - self._refusal_logged >= 30:
                self._refusal_logged = self._refused_at
                log.error("the learner at %s refused this actor's key (%s); trying again every %.0f s", self.address,
                          REFUSALS_SEEN[event], REFUSED_RETRY_S)
