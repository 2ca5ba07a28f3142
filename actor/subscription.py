"""An actor's weights subscription (protos/PROTOCOL.md): the SUB socket of the learner's
broadcasts (of those queued, only the newest matters), the newest version the learner announced,
and the snapshots asked for (`weights_request`) while the policy's weights stay older than an
announced version for STALE_WEIGHTS_S. Weights for another network, or that the policy refuses
(NaN, wrong shapes), are rejected, counted and never loaded.
"""
from __future__ import annotations

import logging
import time
from typing import Callable

import zmq

from common.logs import Rejections
from common.sockets import connected

log = logging.getLogger("actor")

STALE_WEIGHTS_S = 1.0  # ask for a snapshot when a newer version was announced this long ago


class Subscription:
    def __init__(self, actor_id: str, send: Callable[[str, dict], None], rejected: Rejections):
        """send(kind, meta): a message on the control channel; rejected: counts weights refused."""
        self.actor_id, self.send, self.rejected = actor_id, send, rejected
        self.sock = None
        self.policy = None  # the actor's (actor/policy.py): its weights, version and epsilon
        self.latest_version = 0  # the newest the learner announced
        self._announced_at = None  # since when the policy's weights are older than announced
        self._last_request = 0.0

    def open(self, ctx: zmq.Context, address: str, keys) -> None:
        self.sock = connected(ctx, zmq.SUB, address, rcvhwm=4, max_bytes=256 << 20, curve=keys)
        self.sock.setsockopt(zmq.SUBSCRIBE, b"")

    def newest(self) -> list | None:
        """The newest broadcast queued (the frames; None if none), the older ones dropped."""
        newest = None
        while self.sock.poll(0, zmq.POLLIN):
            newest = self.sock.recv_multipart()
        return newest

    def announced(self, version: int) -> None:
        self.latest_version = max(self.latest_version, version)

    def resumed_at(self, version: int) -> None:
        """The learner started again at weights `version`: ask for them, and take them even if
        older than ours (it resumed from a checkpoint older than the weights we hold)."""
        if version < self.policy.version:
            log.info("learner resumed at weights v%d (we hold v%d)", version, self.policy.version)
            self.policy.version = -1
        self.latest_version = version
        self.request()

    def load(self, msg) -> None:
        """A `weights` message, into the policy if it is newer and fits it."""
        m = msg.meta
        if m["net"] != self.policy.net_desc:
            self.rejected("wrong_network", f"weights for {m['net']}", "learner")
            return
        self.policy.epsilon = float(m["epsilon"])
        self.announced(m["version"])
        if m["version"] <= self.policy.version:
            return
        try:
            self.policy.load(m["version"], msg.arrays)
        except ValueError as e:
            self.rejected("bad_weights", str(e), "learner")

    def check_stale(self, now: float) -> None:
        """Ask for a snapshot if ours have been older than the announced version for
        STALE_WEIGHTS_S (at most once per STALE_WEIGHTS_S)."""
        if self.latest_version > self.policy.version:
            self._announced_at = self._announced_at or now
            if now - self._announced_at > STALE_WEIGHTS_S and now - self._last_request > STALE_WEIGHTS_S:
                self.request()
        else:
            self._announced_at = None

    def request(self) -> None:
        self._last_request = time.monotonic()
        self.send("weights_request", {"actor_id": self.actor_id, "have_version": max(self.policy.version, 0)})
