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
from protos import PROTOCOL_VERSION, ProtocolError, decode, encode
from protos.codec import in_version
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
        self._weights_older: dict = {}  # version -> the last broadcast's frames for older peers
        self._published_updates = -1

    def settings(self) -> ActorSettings:
        """What an actor needs to play and stream, and nothing else of the config."""
        cfg = self.ln.cfg
        return ActorSettings(env=dataclasses.asdict(cfg.env), steps_per_message=self.ln.algorithm.steps_per_message(cfg),
                             send_window=cfg.run.send_window, seed=cfg.run.seed, game_timeout_s=cfg.run.game_timeout_s,
                             games=cfg.run.games_per_actor)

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
    def _reply(self, ident: bytes, kind: str, meta: dict, arrays=None, version: int = PROTOCOL_VERSION) -> None:
        try:
            self.control.send_multipart([ident] + encode(kind, meta, arrays, version=version), zmq.NOBLOCK)
        except zmq.ZMQError:
            pass  # peer gone or its queue full: it will ask again

    def status(self, registered: bool, actor_id: str = "") -> dict:
        c = self.ln.c
        return {"registered": registered, "version": c["version"], "epsilon": self.ln.epsilon,
                "global_frames": c["frames"], "stop": self.ln.finished,
                "credit_upto": self.ln.actors.upto(actor_id) if registered else 0}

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
        msg = None
        try:
            msg = decode(body, self.limits, expect=("hello", "heartbeat", "weights_request"))
            m, version = msg.meta, msg.version
            if m["actor_id"].encode() != ident:
                raise ProtocolError("bad_identity", f"actor_id {m['actor_id'][:64]!r} is not the DEALER identity "
                                    f"{peer!r}: set the socket's identity to the actor id", kind=msg.kind)
            if msg.kind == "hello":
                window = self.ln.cfg.run.send_window
                refused = ln.actors.hello(m["actor_id"], m["host"], m["pid"], peer_key, m.get("next_chunk"), window,
                                          version)
                if refused:
                    raise ProtocolError(refused, "this actor id was registered by another key", kind="hello")
        except ProtocolError as e:
            ln.rejected(e.reason, str(e), peer)
            self._reply(ident, "error", e.answer(), version=e.version if msg is None else msg.version)
            return
        if msg.kind == "hello":
            port = ln.cfg.service.port
            self._reply(ident, "welcome", {
                "actor_id": m["actor_id"], "run_id": ln.run_state.run_id, "algo": ln.algorithm.name,
                "settings": self.settings().to_wire(), "net": ln.net, "version": ln.c["version"],
                "ports": {"experience": port + 1, "weights": port + 2}, "credit_upto": ln.actors.upto(m["actor_id"])},
                version=version)
        elif msg.kind == "heartbeat":
            registered = ln.actors.heartbeat(m["actor_id"], m, peer_key)
            self._reply(ident, "status", self.status(registered, m["actor_id"]), version=version)
        elif msg.kind == "weights_request" and self._weights_frames is not None:
            try:
                self.control.send_multipart([ident] + self._weights_in(version), zmq.NOBLOCK, copy=False)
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
        """Validate and ingest one chunk. Every chunk whose sender can be named (its actor_id
        readable, registered, and with CURVE registered by this key) is answered on the
        control socket: a credit, and an `error` if it was rejected."""
        ln = self.ln
        ln.c["wire_bytes"] += sum(len(f) for f in frames)
        msg = err = None
        try:
            msg = decode(frames, self.limits, expect="experience")
        except ProtocolError as e:
            err = e
        field = (lambda k, kind: msg.meta.get(k)) if msg is not None else err.field
        actor_id, chunk = field("actor_id", "str"), field("chunk", "uint")
        named = actor_id is not None and ln.actors.owns(actor_id, peer_key)
        inside = named and ln.actors.in_window(actor_id, chunk)  # one over the window is counted there
        if err is None:
            err = self._ingest(msg, actor_id, chunk, named, inside)
        version = msg.version if msg is not None else err.version
        if err is not None:  # the error first, then the credit that answers the same chunk
            ln.rejected(err.reason, str(err), actor_id or "")
            if named or (actor_id is not None and not ln.actors.bind_keys):  # with CURVE, only to its owner
                self._reply(actor_id.encode(), "error", err.answer(chunk=chunk, episode_id=field("episode_id", "uint"),
                                                                   seq=field("seq", "uint")), version=version)
        if named:
            if inside:
                ln.actors.grant(actor_id, chunk)
            ln.actors.credited(actor_id, alive=err is None)
            self._reply(actor_id.encode(), "credit", {"upto": ln.actors.upto(actor_id)}, version=version)

    def _ingest(self, msg, actor_id: str, chunk: int | None, named: bool, inside: bool) -> ProtocolError | None:
        """Ingest a decoded chunk from its registered owner; the reason it was refused, or None."""
        ln = self.ln
        if actor_id not in ln.actors:
            return ProtocolError("unregistered", f"no hello from actor {actor_id[:64]} since this learner started: "
                                 "send one and wait for the welcome", kind="experience")
        if not named:  # only the key an actor registered with may write its episodes
            return ProtocolError("wrong_peer", f"chunk for actor {actor_id[:64]} from a key that did not register it",
                                 kind="experience")
        if not inside:
            return ProtocolError("over_window", f"chunk {chunk} is at or above the credit granted "
                                 f"({ln.actors.upto(actor_id)}): wait for a credit", kind="experience")
        games = ln.cfg.run.games_per_actor
        if msg.meta.get("game", 0) >= games:  # each game of an actor opens a stream: bounded by the run's
            return ProtocolError("bad_game", f"game {msg.meta['game']} of actor {actor_id[:64]}: this run's actors "
                                 f"play {games} game{'s' * (games > 1)} each (numbered from 0)", kind="experience")
        try:
            ln.ingest(msg)
        except ProtocolError as e:
            e.kind = "experience"
            return e
        return None

    # -- weights ------------------------------------------------------------------------------
    def weights_changed(self) -> bool:
        return self.ln.trainer.updates != self._published_updates

    def publish(self) -> None:
        ln = self.ln
        version = ln.run_state.next_version(ln.trainer.updates)
        meta = {"version": version, "epsilon": ln.epsilon, "global_frames": ln.c["frames"],
                "algo": ln.algorithm.name, "net": ln.net}
        self._weights_frames = encode("weights", meta, to_arrays(ln.trainer.model))
        self._weights_older = {}
        self._published_updates = ln.trainer.updates
        self.pub.send_multipart(self._weights_frames, copy=False)
        for hook in ln.hooks:
            hook.on_weights(version, ln.trainer.model)

    def _weights_in(self, version: int) -> list:
        """The last broadcast's frames in `version` (the same array frames under another header)."""
        if version == PROTOCOL_VERSION:
            return self._weights_frames
        if version not in self._weights_older:
            self._weights_older[version] = in_version(self._weights_frames, version)
        return self._weights_older[version]

    def farewell(self, seconds: float = 1.5) -> None:
        """The run is over: answer heartbeats with stop for a moment so actors leave. (An
        interrupted learner says nothing: its actors wait for it to be resumed.)"""
        end = time.monotonic() + seconds
        while time.monotonic() < end and self.ln.actors.live():
            if self.control.poll(100, zmq.POLLIN):
                self.on_control(*recv_with_peer(self.control))
