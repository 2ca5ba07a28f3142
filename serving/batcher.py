"""The policy server's dynamic batching (as SEED RL and TorchBeast do): which requests one
forward pass answers. It takes every request already queued on the ROUTER socket, then waits for
the other clients active in the last second, at most `max_wait` after the first request and up
to `max_batch` observations; a lone client never waits. It keeps the clients it saw lately and
when; without dynamic batching each request is a batch of its own.
"""
from __future__ import annotations

import time
from typing import Callable

import zmq

from common.logs import Rejections


class Batcher:
    def __init__(self, max_batch: int, max_wait: float, dynamic: bool, rejected: Rejections):
        self.max_batch, self.max_wait, self.dynamic, self.rejected = max_batch, max_wait, dynamic, rejected
        self.active: dict = {}  # client identity -> when it last sent a request

    def gather(self, sock: zmq.Socket, parse: Callable) -> list:
        """The items of one batch, read off `sock` once a request is waiting there; the requests
        answered at once (parse(ident, frames, now) -> (items, replies)) get their replies."""
        items, first, senders = [], time.monotonic(), set()
        while True:
            while sock.poll(0, zmq.POLLIN) and len(items) < self.max_batch and (self.dynamic or not items):
                frames = sock.recv_multipart()
                if len(frames) < 2:
                    self.rejected("empty", "no message after the identity")
                    continue
                now = time.monotonic()
                self.active[frames[0]] = now
                senders.add(frames[0])
                new, replies = parse(frames[0], frames[1:], now)
                items += new
                for ident, body in replies:
                    send(sock, ident, body)
            if not self.dynamic or len(items) >= self.max_batch:
                break
            if len(self.active) > 4 * self.max_batch:  # forget clients gone quiet
                cutoff = time.monotonic() - 1.0
                self.active = {k: t for k, t in self.active.items() if t > cutoff}
            cutoff = time.monotonic() - 1.0
            if not any(t > cutoff for k, t in self.active.items() if k not in senders):
                break  # every recently active client is in this batch: waiting gains nothing
            left = self.max_wait - (time.monotonic() - first)
            if left <= 0 or not sock.poll(max(1, int(left * 1000)), zmq.POLLIN):
                break
        return items


def send(sock: zmq.Socket, ident: bytes, body: list) -> None:
    try:
        sock.send_multipart([ident] + body, zmq.NOBLOCK)
    except zmq.ZMQError:
        pass  # the client is gone or its queue is full: it retries
