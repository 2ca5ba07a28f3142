"""The learner's sockets and what it says on them (protos/PROTOCOL.md): binding (and CURVE),
the control protocol (hello, heartbeat, weights_request), reading experience with a credit back
for each chunk, publishing weights, and the farewell at the end of a run.

It holds the sockets and the last broadcast; the learner it serves (learner/service.py) holds
the run: its actor table, counters, trainer and hooks.
"""
from __future__ import annotations

import dataclasses
import logging
import time

import zmq

from common import security
from common.networks import to_arrays
from common.sockets import bound, recv_with_peer
from protos import ProtocolError, decode, encode
from protos.messages import Limits
from protos.settings import ActorSettings

log = logging.getLogger("learner")

CONTROL_MAX_BYTES = 1 << 20
PUB_MAX_BYTES = 1 << 16  # the weights socket reads nothing but subscriptions


class Wire:
    def __init__(self, learner):
        self.ln, s = learner, learner.cfg.service
        self.limits = Limits(max_message_bytes=s.max_message_mb << 20, max_array_bytes=s.max_message_mb << 20)
        self.control = self.pull = self.pub = None
        self.auth = None  # the CURVE authenticator, with --service.keys
        self.poller = zmq.Poller()
        self._weights_frames = None
        self._published_updates = -1

    def settings(self) -> ActorSettings:
        """What an actor needs to play and stream, and nothing else of the config."""
        cfg = self.ln.cfg
        return ActorSettings(env=dataclasses.asdict(cfg.env), steps_per_message=self.ln.algorithm.steps_per_message(cfg),
                             send_window=cfg.run.send_window, seed=cfg.run.seed, game_timeout_s=cfg.run.game_timeout_s)

    # -- binding ------------------------------------------------------------------------------
    def bind(self, ctx: zmq.Context) -> None:
        s = self.ln.cfg.service
        keys = None
        if s.keys:
            try:
                keys = security.server_keys(s.keys)
            except security.KeysError as e:
                raise SystemExit(str(e)) from None
            self.auth = security.authenticator(ctx, keys)
        elif not security.is_loopback(s.host) and not s.insecure:
            raise SystemExit(f"refusing to listen on {s.host} without authentication: make keys with "
                             f"`doomfleet keys OUT` and pass --service.keys OUT/learner (actors: --keys OUT/actor1), "
                             f"or pass --service.insecure true on a trusted network")
        maxb = self.limits.max_message_bytes + (1 << 20)
        try:
            self.control = bound(ctx, zmq.ROUTER, s.host, s.port, max_bytes=CONTROL_MAX_BYTES, curve=keys)
            self.pull = bound(ctx, zmq.PULL, s.host, s.port + 1, max_bytes=maxb, rcvhwm=s.rcvhwm, curve=keys)
            self.pub = bound(ctx, zmq.PUB, s.host, s.port + 2, max_bytes=PUB_MAX_BYTES, sndhwm=4, curve=keys)
            for hook in self.ln.hooks:
                hook.bind(ctx, s.host, keys)
        except zmq.ZMQError as e:
            raise SystemExit(f"cannot listen on {s.host}:{s.port}..{s.port + 3} ({e}); is another learner "
                             f"running? pick another --service.port") from None
        self.poller.register(self.control, zmq.POLLIN)
        self.poller.register(self.pull, zmq.POLLIN)

    def wait(self, timeout_ms: int) -> None:
        self.poller.poll(timeout_ms)

    def close(self) -> None:
        if self.auth is not None:
            self.auth.stop()

    # -- control ------------------------------------------------------------------------------
    def _reply(self, ident: bytes, kind: str, meta: dict, arrays=None) -> None:
        try:
            self.control.send_multipart([ident] + encode(kind, meta, arrays), zmq.NOBLOCK)
        except zmq.ZMQError:
            pass  # peer gone or its queue full: it will ask again

    def status(self, registered: bool) -> dict:
        c = self.ln.c
        return {"registered": registered, "version": c["version"], "epsilon": self.ln.epsilon,
                "global_frames": c["frames"], "stop": self.ln.finished}

    def serve_control(self) -> None:
        while self.control.poll(0, zmq.POLLIN):
            self.on_control(*recv_with_peer(self.control))

    def on_control(self, frames: list, peer_key: str | None = None) -> None:
        ln = self.ln
        if len(frames) < 2:
            ln.rejected("empty", "no message after the identity")
            return
        ident, body = frames[0], frames[1:]
        peer = ident[:64].decode("utf-8", "replace")
        try:
            msg = decode(body, self.limits, expect=("hello", "heartbeat", "weights_request"))
        except ProtocolError as e:
            ln.rejected(e.reason, str(e), peer)
            self._reply(ident, "error", {"reason": str(e)[:500]})
            return
        m = msg.meta
        if msg.kind == "hello":
            if m["actor_id"].encode() != ident:
                ln.rejected("bad_identity", "actor_id differs from the socket identity", peer)
                self._reply(ident, "error", {"reason": "actor_id must equal the DEALER identity"})
                return
            refused = ln.actors.hello(m["actor_id"], m["host"], m["pid"], peer_key)
            if refused:
                ln.rejected(refused, "hello for an actor registered with another key", peer)
                self._reply(ident, "error", {"reason": "wrong_peer: this actor id belongs to another key"})
                return
            port = ln.cfg.service.port
            self._reply(ident, "welcome", {
                "actor_id": m["actor_id"], "run_id": ln.run_state.run_id, "algo": ln.algorithm.name,
                "settings": self.settings().to_wire(), "net": ln.net, "version": ln.c["version"],
                "ports": {"experience": port + 1, "weights": port + 2}})
        elif msg.kind == "heartbeat":
            self._reply(ident, "status", self.status(ln.actors.heartbeat(m["actor_id"], m, peer_key)))
        elif msg.kind == "weights_request" and self._weights_frames is not None:
            try:
                self.control.send_multipart([ident] + self._weights_frames, zmq.NOBLOCK, copy=False)
            except zmq.ZMQError:
                pass

    # -- experience -------------------------------------------------------------------------
    def read_experience(self, most: int) -> int:
        """Read up to `most` chunks while the trainer takes them; returns how many were read."""
        n = 0
        while n < most and self.ln.may_ingest() and self.pull.poll(0, zmq.POLLIN):
            self.on_experience(*recv_with_peer(self.pull))
            n += 1
        return n

    def on_experience(self, frames: list, peer_key: str | None = None) -> None:
        ln = self.ln
        ln.c["wire_bytes"] += sum(len(f) for f in frames)
        msg = None
        try:
            msg = decode(frames, self.limits, expect="experience")
            if ln.actors.bind_keys and not ln.actors.owns(msg.meta["actor_id"], peer_key):
                # only the key an actor registered with may write its episodes
                raise ProtocolError("wrong_peer", f"chunk for actor {msg.meta['actor_id'][:64]} from a key "
                                    "that did not register it")
            ln.ingest(msg)
        except ProtocolError as e:
            ln.rejected(e.reason, str(e))
            if msg is not None:  # decoded, so we know whose window to reopen
                self._credit(msg.meta["actor_id"], alive=False)
            return
        self._credit(msg.meta["actor_id"], alive=True)

    def _credit(self, actor_id: str, alive: bool) -> None:
        self.ln.actors.credited(actor_id, alive)
        self._reply(actor_id.encode(), "credit", {"n": 1})

    # -- weights ------------------------------------------------------------------------------
    def weights_changed(self) -> bool:
        return self.ln.trainer.updates != self._published_updates

    def publish(self) -> None:
        ln = self.ln
        version = ln.run_state.next_version(ln.trainer.updates)
        meta = {"version": version, "epsilon": ln.epsilon, "global_frames": ln.c["frames"],
                "algo": ln.algorithm.name, "net": ln.net}
        self._weights_frames = encode("weights", meta, to_arrays(ln.trainer.model))
        self._published_updates = ln.trainer.updates
        self.pub.send_multipart(self._weights_frames, copy=False)
        for hook in ln.hooks:
            hook.on_weights(version, ln.trainer.model)

    def farewell(self, seconds: float = 1.5) -> None:
        """The run is over: answer heartbeats with stop for a moment so actors leave. (An
        interrupted learner says nothing: its actors wait for it to be resumed.)"""
        end = time.monotonic() + seconds
        while time.monotonic() < end and self.ln.actors.live():
            if self.control.poll(100, zmq.POLLIN):
                self.on_control(*recv_with_peer(self.control))
