"""ZeroMQ socket helpers: deliberate high-water marks, MAXMSGSIZE on bound sockets, linger,
reconnect intervals, and receives that poll with a timeout instead of hanging."""
from __future__ import annotations

import re

import zmq

from common.security import ACTORS, ClientKeys, ServerKeys, as_client, as_server

_ADDR = re.compile(r"^tcp://(?P<host>[^:/]+|\[[0-9a-fA-F:]+\]):(?P<port>\d{1,5})$")


def parse_address(address: str) -> tuple[str, int]:
    """'tcp://HOST:PORT' -> (HOST, PORT), with an error that says what is expected."""
    m = _ADDR.match(address)
    if not m or not 0 < int(m["port"]) < 65536:
        raise ValueError(f"learner address {address!r} is not of the form tcp://HOST:PORT")
    return m["host"], int(m["port"])


def bound(ctx: zmq.Context, kind: int, host: str, port: int, *, max_bytes: int,
          rcvhwm: int = 1000, sndhwm: int = 1000, curve: ServerKeys | None = None,
          domain: str = ACTORS) -> zmq.Socket:
    """A bound socket that refuses messages over max_bytes (peers sending them are dropped);
    with `curve`, a CURVE server (the context's authenticator decides who may connect, by the
    socket's ZAP `domain`: common.security.ACTORS or CLIENTS)."""
    s = ctx.socket(kind)
    as_server(s, curve)
    if curve is not None:
        s.setsockopt(zmq.ZAP_DOMAIN, domain.encode())
    s.setsockopt(zmq.LINGER, 0)
    s.setsockopt(zmq.MAXMSGSIZE, max_bytes)
    s.setsockopt(zmq.RCVHWM, rcvhwm)
    s.setsockopt(zmq.SNDHWM, sndhwm)
    if kind == zmq.ROUTER:
        s.setsockopt(zmq.ROUTER_MANDATORY, 0)
    s.bind(f"tcp://{host}:{port}")
    return s


def connected(ctx: zmq.Context, kind: int, address: str, **options) -> zmq.Socket:
    """A socket made by prepared(ctx, kind, **options) and connected to `address`."""
    return connect(prepared(ctx, kind, **options), address)


def prepared(ctx: zmq.Context, kind: int, *, sndhwm: int = 1000, rcvhwm: int = 1000, identity: bytes | None = None,
             max_bytes: int | None = None, curve: ClientKeys | None = None, immediate: bool = False) -> zmq.Socket:
    """A socket ready to connect: linger 0 (a dying actor must not hang on unsent data), quick
    reconnects with back-off, and bounded queues; with `curve`, a CURVE client; `immediate`:
    messages queue only on a completed connection (ZMQ_IMMEDIATE), so a send while the peer is
    away fails at once instead of waiting to arrive with everything else on reconnect. What
    must see the first handshake (a socket monitor) is attached before connect()."""
    s = ctx.socket(kind)
    as_client(s, curve)
    s.setsockopt(zmq.LINGER, 0)
    s.setsockopt(zmq.SNDHWM, sndhwm)
    s.setsockopt(zmq.RCVHWM, rcvhwm)
    s.setsockopt(zmq.RECONNECT_IVL, 100)
    s.setsockopt(zmq.RECONNECT_IVL_MAX, 2000)
    if max_bytes:
        s.setsockopt(zmq.MAXMSGSIZE, max_bytes)
    if identity:
        s.setsockopt(zmq.IDENTITY, identity)
    if immediate:
        s.setsockopt(zmq.IMMEDIATE, 1)
    return s


def connect(s: zmq.Socket, address: str, monitor: zmq.Socket | None = None) -> zmq.Socket:
    """s, connected to `address`; on an address ZeroMQ refuses (a host it cannot parse) s and
    its monitor are closed, so no socket is left behind, and the error raised."""
    try:
        s.connect(address)
    except zmq.ZMQError:
        if monitor is not None:
            s.disable_monitor()
            monitor.close(linger=0)
        s.close(linger=0)
        raise
    return s


def recv_frames(sock: zmq.Socket, timeout_ms: int) -> list | None:
    """One multipart message, or None after timeout_ms."""
    if sock.poll(timeout_ms, zmq.POLLIN):
        return sock.recv_multipart(copy=True)
    return None


def recv_with_peer(sock: zmq.Socket) -> tuple[list, str | None]:
    """One multipart message as bytes, and the CURVE public key (z85) its sender authenticated
    with, or None on a socket without CURVE."""
    frames = sock.recv_multipart(copy=False)
    try:
        peer = frames[-1].get("User-Id")
    except zmq.ZMQError:  # no such property: not an authenticated connection
        peer = None
    return [f.bytes for f in frames], peer
