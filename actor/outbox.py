"""An actor's experience, out, under credit-based flow control (protos/PROTOCOL.md): the PUSH
socket to the learner's experience port, the chunks' numbers (0, 1, 2, ... for this process),
the credit window (the learner's newest grant: the chunks numbered below `credit_upto` may go),
what waiting costs (the time blocked on credit: a slow learner) and the chunks dropped, and what
the learner said of the chunks it refused (its `error` replies, counted by reason).
"""
from __future__ import annotations

import logging
import time
from typing import Callable

import zmq

from common.logs import Rejections
from common.sockets import connected
from protos import encode

log = logging.getLogger("actor")


class Outbox:
    def __init__(self, stopping: Callable[[], bool], wait: Callable[[int], None]):
        """stopping() -> whether the actor stops (what waits gives up); wait(ms): serve the rest
        of the link for up to ms while a chunk waits (heartbeats and new weights still flow)."""
        self.stopping, self.wait = stopping, wait
        self.push = None
        self.next_chunk = 0  # the number of the next experience chunk (0, 1, 2, ... for this process)
        self.credit_upto = 0  # chunks numbered below this may be sent (the learner's newest grant)
        self.blocked_s = 0.0  # time spent waiting for the learner's credit (a slow learner)
        self.dropped = 0
        self.refused = Rejections(log, "chunk (the learner's error)")  # what the learner said of our chunks

    def open(self, ctx: zmq.Context, address: str, keys) -> None:
        self.push = connected(ctx, zmq.PUSH, address, sndhwm=2, curve=keys, immediate=True)

    def grant(self, upto: int) -> None:
        """The learner's grant: absolute, the newest stands (a repeated or stale one cannot inflate it)."""
        self.credit_upto = upto

    def refusal(self, meta: dict) -> None:
        """The learner's `error` about a chunk of ours."""
        self.refused(meta["reason"], f"{meta['detail']} (chunk {meta.get('chunk')}, episode {meta.get('episode_id')}, "
                     f"seq {meta.get('seq')})", "learner")

    def send(self, meta: dict, arrays: dict, before_send=None) -> None:
        """Number and send one chunk. Wait for credit (the learner grants chunks numbered below
        `credit_upto`, send_window beyond the last it read), then for room in the socket's
        queue; meanwhile keep serving the control and weights sockets so heartbeats and new
        weights still flow. At most `send_window` chunks are ever on their way to the learner,
        so the data it reads is fresh."""
        waited = time.monotonic()
        while self.next_chunk >= self.credit_upto and not self.stopping():
            self.wait(20)
        self.blocked_s += time.monotonic() - waited
        if self.stopping():
            self.dropped += 1
            return
        frames = encode("experience", {**meta, "chunk": self.next_chunk}, arrays)
        if before_send is not None:
            before_send()
        while not self.stopping():
            try:
                self.push.send_multipart(frames, zmq.NOBLOCK, copy=False)
                self.next_chunk += 1
                return
            except zmq.Again:  # the learner is away (immediate: nothing queues for it)
                self.wait(50)
        self.dropped += 1
