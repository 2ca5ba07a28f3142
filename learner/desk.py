"""The learner's front desk: what it answers on the control socket (hello -> welcome,
heartbeat -> status, weights_request -> weights), and each experience chunk taken through the
gate (learner/gate.py), answered with a credit and, if it was refused, an error.

It keeps no state of its own: the actor table (learner/actors.py) keeps who registered, the
gate keeps the episode streams, and the learner tells it, at each call, where the run stands
(`Facts`) and what takes an admitted chunk.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Callable

from common.logs import Rejections
from learner.actors import ActorTable
from learner.gate import Chunk, Gate
from learner.wire import Received, Wire
from protos import ProtocolError

log = logging.getLogger("learner")

MAX_CHUNK = 2**63  # chunk numbers stay below it, so every grant (number + 1 + window) fits a uint64


@dataclass(frozen=True)
class Facts:
    """Where the run stands, as a status reply tells it."""

    version: int  # the weights version last published
    epsilon: float  # the exploration rate of the learner's schedule
    frames: int  # game frames played in the run
    finished: bool  # the budget is spent: actors are told to leave


class Desk:
    def __init__(self, wire: Wire, actors: ActorTable, gate: Gate, rejected: Rejections, welcome: dict,
                 window: int, seeds: Callable[[], int] | None = None):
        """welcome: the welcome's fields that do not change over the process's life (run_id,
        algo, settings, net, ports); window: settings.send_window; seeds: () -> a new actor's
        own seed (learner/actors.py's ActorSeeds), which its welcomes carry in settings.actor_seed."""
        self.wire, self.actors, self.gate, self.rejected = wire, actors, gate, rejected
        self.welcome, self.window, self.seeds = welcome, window, seeds
        self.place = None  # a learner group's rank 0: () -> the address of the rank a new actor should join, or None

    # -- control ------------------------------------------------------------------------------
    def serve_control(self, facts: Facts, timeout_ms: int = 0) -> None:
        for r in self.wire.control_messages(timeout_ms):
            self.on_control(r, facts)

    def on_control(self, r: Received, facts: Facts) -> None:
        peer = r.ident[:64].decode("utf-8", "replace")
        try:
            if r.error is not None:
                raise r.error
            m = r.msg.meta
            if m["actor_id"].encode() != r.ident:
                raise ProtocolError("bad_identity", f"actor_id {m['actor_id'][:64]!r} is not the DEALER identity "
                                    f"{peer!r}: set the socket's identity to the actor id", kind=r.msg.kind)
            answer = self._answer(r, m, facts)
        except ProtocolError as e:
            self.rejected(e.reason, str(e), peer)
            self.wire.reply(r.ident, "error", e.answer(), version=r.version)
            return
        if answer is not None:
            self.wire.reply(r.ident, *answer, version=r.version)

    def _answer(self, r: Received, m: dict, facts: Facts):
        """(kind, meta) of the reply to a valid control message; None: the weights were sent."""
        kind = r.msg.kind
        if kind == "hello":
            if m["role"] != "actor":
                raise ProtocolError("bad_field", f"role {m['role'][:64]!r}: only actors say hello to a learner "
                                    "(role \"actor\"); policy clients use the policy port", kind=kind)
            if m.get("next_chunk", 0) >= MAX_CHUNK:  # grants beyond it would not fit a uint64
                raise ProtocolError("bad_field", f"next_chunk must be below 2^63, got {m['next_chunk']}", kind=kind)
            new = m["actor_id"] not in self.actors
            if self.actors.hello(m["actor_id"], m["host"], m["pid"], r.key, m.get("next_chunk"), self.window,
                                 r.version):
                raise ProtocolError("wrong_peer", "this actor id was registered by another key", kind=kind)
            welcome = {**self.welcome, "actor_id": m["actor_id"], "version": facts.version,
                       "credit_upto": self.actors.upto(m["actor_id"])}
            if self.seeds is not None:  # one seed an actor id's life: a hello said again gets the same
                entry = self.actors.get(m["actor_id"])
                if new and not m.get("next_chunk"):
                    entry["seed"] = self.seeds()
                # None: a process that streamed before this learner knew it (an earlier start of it)
                # plays the seed it was given then; it is not told another, and actors.json shows null
                if entry["seed"] is not None:
                    welcome["settings"] = {**welcome["settings"], "actor_seed": entry["seed"]}
            elsewhere = self.place() if new and self.place is not None else None
            if elsewhere:  # a learner group's rank 0 balances its ranks (an actor that stays is served here)
                welcome["redirect"] = elsewhere
                self.actors.sent_away(m["actor_id"])
            return "welcome", welcome
        if kind == "heartbeat":
            registered = self.actors.heartbeat(m["actor_id"], m, r.key)
            return "status", {"registered": registered, "version": facts.version, "epsilon": facts.epsilon,
                              "global_frames": facts.frames, "stop": facts.finished,
                              "credit_upto": self.actors.upto(m["actor_id"]) if registered else 0}
        # weights_request
        if not self.actors.owns(m["actor_id"], r.key):
            raise ProtocolError("unregistered", f"no hello from actor {m['actor_id'][:64]} since this learner "
                                "started (or from another key): send one and wait for the welcome", kind=kind)
        self.wire.send_weights(r.ident, r.version)
        return None

    # -- experience ---------------------------------------------------------------------------
    def read_chunks(self, most: int, go_on: Callable[[], bool], take: Callable[[Chunk], None], version: int) -> int:
        """Read up to `most` chunks while go_on() says the learner takes them; each admitted
        one goes to take(). Returns how many were read."""
        n = 0
        for r in self.wire.chunks(most, go_on):
            self.on_chunk(r, take, version)
            n += 1
        return n

    def on_chunk(self, r: Received, take: Callable[[Chunk], None], version: int) -> None:
        """Every chunk whose sender can be named (its actor_id readable, registered, and with
        CURVE registered by this key) is answered: a credit, and an `error` first if it was
        refused."""
        v = self.gate.admit(r.msg, r.error, r.key, version)
        error = v.error
        if v.chunk is not None:
            try:
                take(v.chunk)
            except ProtocolError as e:  # an assembler is given only admitted chunks: a bug if it refuses
                log.error("an admitted chunk was refused by the algorithm: %s", e)
                error, e.kind = e, "experience"
        actor_id = v.actor_id
        if error is not None:
            self.rejected(error.reason, str(error), actor_id or "")
            if v.named or (actor_id is not None and not self.actors.bind_keys):  # with CURVE, only to its owner
                self.wire.reply(actor_id.encode(), "error", error.answer(**v.answer), version=r.version)
        if v.named:
            if v.inside:
                self.actors.grant(actor_id, v.answer["chunk"])
            self.actors.credited(actor_id, alive=error is None,
                                 version=v.chunk.meta["policy_version"] if v.chunk is not None and error is None else None)
            self.wire.reply(actor_id.encode(), "credit", {"upto": self.actors.upto(actor_id)}, version=r.version)

    # -- the end ------------------------------------------------------------------------------
    def farewell(self, facts: Facts, seconds: float = 1.5) -> None:
        """The run is over: answer heartbeats with stop for a moment so actors leave. (An
        interrupted learner says nothing: its actors wait for it to be resumed.)"""
        end = time.monotonic() + seconds
        while time.monotonic() < end and self.actors.live():
            self.serve_control(facts, timeout_ms=100)

    def stay(self, facts: Facts, beat: Callable[[], None], should_stop: Callable[[], bool]) -> None:
        """--run.when_done serve: after the farewell, until stopped, answer every actor that
        comes (late, or restarted) with stop, while beat() keeps the rest alive (the health
        endpoint, the epochs' evaluations); the hooks (the policy service) answer on their own."""
        while not should_stop():
            beat()
            self.serve_control(facts, timeout_ms=200)
