"""The gate: every check an experience chunk passes before any algorithm sees it, in one
ordered pass (protos/PROTOCOL.md, "Admitting a chunk", lists the same order).

The codec (protos/codec.py) has already read the message against the `experience` schema:
its fields' types, its arrays' dtypes and symbolic shapes, and the sizes. The gate then asks,
in this order, and the first rule broken names the refusal:

1. registered: the actor id sent a `hello` to this learner          `unregistered`
2. owner: with CURVE, from the key that registered the id            `wrong_peer`
   ... and in the protocol version its hello spoke                  `wrong_version`
3. window: numbered below the credit granted                         `over_window`
4. fresh: numbered above every chunk already read from this actor    `repeated_chunk`
5. game: below the run's `settings.games`                            `bad_game`
6. arrays: exactly those the algorithm declares                      `missing_array`, `unknown_array`
7. fields: 1 <= n_steps <= steps_per_message, not terminal and truncated together   `bad_field`
8. layout: frames of the run's size, as many as the layout needs; the shapes the algorithm
   declares for its own arrays (A3C's LSTM state)                   `bad_shape`
9. values: actions in range, finite rewards; the bounds the algorithm declares for its own
   arrays (finite, log-probabilities <= 0, priorities >= 0)          `bad_value`
10. episode: continues its stream's open episode, or opens a new one `bad_sequence`

An algorithm declares each array it asks of actors beyond the base four with an `ArrayCheck`
(its record's `arrays`, learner/algos/base.py); the gate knows no array by name but those four.

What passes comes out as a `Chunk`: the arrays, the stream it continues and what the
algorithm's assembler kept of that stream (its `tail`), and sane counters (frames played,
policy lag). An assembler receives only admitted chunks and cannot refuse one; once it has
applied a chunk, `applied` moves the stream on. A stream is one game of one actor; a chunk is
applied whole or not at all, and no episode is ever stitched onto another.
"""
from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from protos import Message, ProtocolError
from protos.experience import ObsSpec, expected_frames
from protos.settings import REQUIRED_ARRAYS as BASE_ARRAYS  # every chunk carries them; an algorithm may add more
SUMMARY_KEYS = ("score", "raw_score", "steps", "frames", "kills")  # of `episode`, the numbers kept
MAX_OPEN = 4096  # open episode streams kept; the longest idle goes first


@dataclass(frozen=True)
class ArrayCheck:
    """What the gate asks of an array an algorithm declares (beyond what the codec checked of
    it: its dtype and symbolic shape, protos/messages.py): its shape, a function of the run's
    spec (None: the codec's check alone), and its values: finite, and within [low, high]
    (`means` says what the bound is, for the refusal)."""

    shape: Callable[[ObsSpec], tuple] | None = None
    finite: bool = True
    low: float | None = None
    high: float | None = None
    means: str = ""


LOG_PROBABILITIES = ArrayCheck(high=1e-6, means="<= 0 (log-probabilities)")  # (float32 rounding allowed for)


@dataclass(frozen=True)
class Rules:
    """What a chunk of this run must be."""

    spec: ObsSpec
    arrays: tuple = BASE_ARRAYS  # every array a chunk carries (the algorithm's record declares them)
    games: int = 1  # settings.games
    steps_per_message: int = 1024  # settings.steps_per_message: the most steps a chunk holds
    action_repeat: int = 1  # env.action_repeat: bounds frames_played
    checks: dict = field(default_factory=dict)  # array -> ArrayCheck, for those beyond the base four (default: finite)

    def check_of(self, name: str) -> ArrayCheck:
        return self.checks.get(name, DEFAULT_CHECK)


DEFAULT_CHECK = ArrayCheck()


@dataclass
class Chunk:
    """An admitted chunk, and where its stream stands."""

    meta: dict
    arrays: dict
    stream: tuple  # (actor_id, game)
    tail: object  # what the assembler kept of the stream after its last chunk; None: a first chunk
    step: int  # the episode step of the chunk's first transition
    frames_played: int  # game frames its actions advanced (the actor's figure, if it is sane)
    lag: int  # weights versions between acting and now (0 for a version ahead of the learner's)

    @property
    def n_steps(self) -> int:
        return self.meta["n_steps"]

    @property
    def ends(self) -> bool:
        return bool(self.meta["terminal"] or self.meta["truncated"])


@dataclass
class Verdict:
    """What the gate made of one message on the experience socket, and whom to answer."""

    chunk: Chunk | None = None
    error: ProtocolError | None = None
    actor_id: str | None = None  # the sender, as far as it could be read
    named: bool = False  # registered (to this key): the sender is answered with a credit
    inside: bool = False  # within its grant: reading it moves the grant
    answer: dict = field(default_factory=dict)  # chunk, episode_id, seq: what an error names


def episode_summary(meta: dict) -> dict | None:
    """The finite numbers of a closing chunk's `episode` map (others are ignored)."""
    raw = meta.get("episode")
    if not isinstance(raw, dict):
        return None
    return {k: float(v) for k in SUMMARY_KEYS if type(v := raw.get(k)) in (int, float) and math.isfinite(v)}


class Gate:
    """Admits or refuses decoded chunks; keeps each stream's open episode. `actors` (the
    learner's ActorTable) answers the sender checks 1-4; without one (a stream fed locally, as
    in tests and benchmarks) they are skipped."""

    def __init__(self, rules: Rules, actors=None, max_open: int = MAX_OPEN):
        self.rules, self.actors, self.max_open = rules, actors, max_open
        self._arrays = frozenset(rules.arrays)
        self._own = tuple((name, rules.check_of(name)) for name in rules.arrays if name not in BASE_ARRAYS)
        # (actor, game) -> (episode_id, next seq, tail, steps applied so far)
        self.open: collections.OrderedDict = collections.OrderedDict()

    def admit(self, msg: Message | None, error: ProtocolError | None = None, key: str | None = None,
              version: int = 0) -> Verdict:
        """The verdict on a message as the codec left it: decoded (msg), or refused there (error).
        version: the weights version now (for the policy lag)."""
        read = (lambda k, kind: msg.meta.get(k)) if msg is not None else error.field
        v = Verdict(error=error, actor_id=read("actor_id", "id"),
                    answer={k: read(k, "uint") for k in ("chunk", "episode_id", "seq")})
        number = v.answer["chunk"]
        if self.actors is None:
            v.named = v.inside = True
        elif v.actor_id is not None:
            v.named = self.actors.owns(v.actor_id, key)
            v.inside = v.named and self.actors.in_window(v.actor_id, number)  # one over it is counted there
        if error is None:
            try:
                v.chunk = self._check(msg, v, key, number, version)
            except ProtocolError as e:
                v.error = e
        if v.error is not None:
            v.error.kind = "experience"
        return v

    def _check(self, msg: Message, v: Verdict, key, number, version: int) -> Chunk:
        m, a, r = msg.meta, msg.arrays, self.rules
        who = (v.actor_id or "")[:64]
        if self.actors is not None:
            if v.actor_id not in self.actors:
                raise ProtocolError("unregistered", f"no hello from actor {who} since this learner started: "
                                    "send one and wait for the welcome")
            if not v.named:
                raise ProtocolError("wrong_peer", f"chunk for actor {who} from a key that did not register it")
            spoke = self.actors.protocol(v.actor_id)
            if msg.version != spoke:
                raise ProtocolError("wrong_version", f"actor {who} registered speaking version {spoke}: its chunks "
                                    f"must be version {spoke}, this one is {msg.version}")
            if not v.inside:
                raise ProtocolError("over_window", f"chunk {number} is at or above the credit granted "
                                    f"({self.actors.upto(v.actor_id)}): wait for a credit")
            if self.actors.read_before(v.actor_id, number):
                raise ProtocolError("repeated_chunk", f"chunk {number} is not above the last chunk read from "
                                    f"{who} ({self.actors.last_read(v.actor_id)}): numbers are never reused")
        game = m.get("game", 0)
        if game >= r.games:
            raise ProtocolError("bad_game", f"game {game} of actor {who}: this run's actors play {r.games} "
                                f"game{'s' * (r.games > 1)} each (numbered from 0)")
        self._check_arrays(a)
        n = m["n_steps"]
        if not 1 <= n <= r.steps_per_message:
            raise ProtocolError("bad_field", f"n_steps={n} outside [1, {r.steps_per_message}] "
                                "(settings.steps_per_message)")
        if m["terminal"] and m["truncated"]:
            raise ProtocolError("bad_field", "a step cannot be both terminal and truncated")
        self._check_layout(m, a)
        self._check_values(a)
        stream = (m["actor_id"], game)
        tail, step = self._continues(m, stream)
        return Chunk(m, a, stream, tail, step, self._frames_played(m, len(a["frames"])),
                     max(0, version - m["policy_version"]))

    def _check_arrays(self, a: dict) -> None:
        missing = self._arrays - a.keys()
        if missing:
            raise ProtocolError("missing_array", f"{', '.join(sorted(missing))}: this learner's algorithm needs "
                                f"{', '.join(self.rules.arrays)} (settings.arrays)")
        extra = a.keys() - self._arrays
        if extra:
            raise ProtocolError("unknown_array", f"{', '.join(sorted(extra))}: this learner's algorithm takes "
                                f"{', '.join(self.rules.arrays)} only (settings.arrays)")

    def _check_layout(self, m: dict, a: dict) -> None:
        spec = self.rules.spec
        frames = a["frames"]
        if frames.shape[1:] != (spec.height, spec.width):
            raise ProtocolError("bad_shape", f"frames are {frames.shape[1:]}, run uses {(spec.height, spec.width)}")
        want = expected_frames(m["n_steps"], m["first"], m["terminal"], spec)
        if frames.shape[0] != want:
            raise ProtocolError("bad_shape", f"{frames.shape[0]} frames for {m['n_steps']} steps, layout needs {want}")
        for name, check in self._own:
            if check.shape is not None and a[name].shape != (need := tuple(check.shape(spec))):
                raise ProtocolError("bad_shape", f"{name} is {a[name].shape}, this run's is {need}")

    def _check_values(self, a: dict) -> None:
        actions, n_actions = a["actions"], self.rules.spec.n_actions
        if actions.size and (actions.min() < 0 or actions.max() >= n_actions):
            raise ProtocolError("bad_value", f"action outside [0, {n_actions})")
        for name in ("rewards", "raw_rewards"):
            if not np.isfinite(a[name]).all():
                raise ProtocolError("bad_value", f"{name} not finite")
        for name, check in self._own:
            x = a[name]
            if check.finite and not np.isfinite(x).all():
                raise ProtocolError("bad_value", f"{name} not finite")
            if (check.low is not None and (x < check.low).any()) or (check.high is not None and (x > check.high).any()):
                bounds = check.means or f"in [{check.low}, {check.high}]"
                raise ProtocolError("bad_value", f"{name} must be {bounds}")

    def _continues(self, m: dict, stream: tuple) -> tuple:
        """(tail, step) the chunk continues from: (None, 0) for an episode's first chunk."""
        if m["first"]:
            if m["seq"] != 0:
                raise ProtocolError("bad_sequence", "first chunk must have seq 0")
            return None, 0
        entry = self.open.get(stream)
        if entry is None or entry[0] != m["episode_id"] or entry[1] != m["seq"]:
            raise ProtocolError("bad_sequence", f"chunk {m['seq']} does not continue an open episode of "
                                f"{stream[0][:64]} (game {stream[1]})")
        return entry[2], entry[3]

    def _frames_played(self, m: dict, sent: int) -> int:
        """Frames the chunk's actions advanced (what epsilon anneals over): the actor's figure
        where it lies between what the frames sent show and what the steps can have played."""
        first = self.rules.spec.history * int(m["first"])  # a first stack is played (history - 1 frames) or padded
        most = m["n_steps"] * self.rules.action_repeat + first
        played = m.get("frames_played")
        return played if played is not None and sent - first <= played <= most else sent + int(m["terminal"])

    def through(self, msg: Message, apply):
        """Admit a chunk and apply it, apply(chunk) -> (result, tail), as the learner does: a
        stream fed locally (tests, benchmarks). Returns the result; raises the refusal."""
        v = self.admit(msg)
        if v.error is not None:
            raise v.error
        result, tail = apply(v.chunk)
        self.applied(v.chunk, tail)
        return result

    def applied(self, chunk: Chunk, tail) -> dict | None:
        """The assembler applied the chunk and kept `tail` of its stream: the stream moves on
        (its episode closes at a terminal or truncated chunk). Returns the summary of the
        episode it closed, if any."""
        m, stream = chunk.meta, chunk.stream
        if chunk.ends:
            self.open.pop(stream, None)
            return episode_summary(m)
        self.open[stream] = (m["episode_id"], m["seq"] + 1, tail, chunk.step + m["n_steps"])
        self.open.move_to_end(stream)
        while len(self.open) > self.max_open:
            self.open.popitem(last=False)
        return None
