"""The policy server's requests (protos/PROTOCOL.md: `policy_info_request`, `act`,
`session_reset`), each decoded and checked on arrival: answered at once (the policy's info, a
session reset, or an `error` naming its reason, counted), or made into the observations that
wait for the batch's forward pass (`Item`), raw screens preprocessed into their session's stack.
"""
from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from common.config import EnvConfig
from common.logs import Rejections
from protos import PROTOCOL_VERSION, ProtocolError, decode, encode
from protos.experience import ObsSpec
from protos.messages import Limits
from serving.sessions import Sessions

REQUESTS = ("policy_info_request", "act", "session_reset")


@dataclasses.dataclass
class Item:
    """One observation of a request, waiting for the batch's forward pass."""

    ident: bytes
    request_id: int
    stack: np.ndarray  # (history, h, w) uint8
    session: str | None
    greedy: bool  # A3C: the most probable action rather than a sample
    epsilon: float  # DQN: exploration
    version: int = PROTOCOL_VERSION  # the protocol version the request came in, and its answer goes out in


class Requests:
    def __init__(self, env: EnvConfig, spec: ObsSpec, max_batch: int, limits: Limits, sessions: Sessions,
                 has_weights: Callable[[], bool], info: Callable[[], dict], rejected: Rejections):
        """info() -> what a `policy_info` answer says; rejected: counts what is refused."""
        self.env, self.spec, self.max_batch, self.limits = env, spec, max_batch, limits
        self.sessions, self.has_weights, self.info, self.rejected = sessions, has_weights, info, rejected

    def parse(self, ident: bytes, frames: list, now: float) -> tuple[list, list]:
        """(items to batch, immediate replies as (ident, frames)) of one request."""
        try:
            msg = decode(frames, self.limits, expect=REQUESTS)
        except ProtocolError as e:
            return [], [(ident, self._refuse(ident, e, e.field("request_id", "uint"), e.version))]
        m, rid, v = msg.meta, msg.meta.get("request_id", 0), msg.version
        try:
            if msg.kind == "policy_info_request":
                return [], [(ident, encode("policy_info", dict(self.info(), request_id=rid), version=v))]
            if msg.kind == "session_reset":
                self.sessions.drop(m["session"])
                return [], [(ident, encode("policy_info", dict(self.info(), request_id=rid), version=v))]
            return self._act(ident, msg, rid, v, now), []
        except ProtocolError as e:
            e.kind = msg.kind
            return [], [(ident, self._refuse(ident, e, rid, v))]

    def _act(self, ident: bytes, msg, rid: int, v: int, now: float) -> list:
        """The items of an `act` request (ProtocolError for one that cannot be answered)."""
        m = msg.meta
        if not self.has_weights():
            raise ProtocolError("no_weights", "the server has no weights yet; try again shortly")
        session = self.sessions.open(m["session"], now) if m.get("session") else None
        if m.get("reset") and session is not None:
            session.restart()
        greedy, eps = bool(m.get("greedy", False)), float(m.get("epsilon", 0.0))
        if not 0.0 <= eps <= 1.0:
            raise ProtocolError("bad_value", f"epsilon must be in [0, 1], got {eps}")
        if "screens" in msg.arrays:
            if session is None:
                raise ProtocolError("missing_field", "raw screens need a session (their history is kept there)")
            if "obs" in msg.arrays or not 1 <= len(msg.arrays["screens"]) <= 64:
                raise ProtocolError("bad_shape", "send 1 to 64 raw screens, and no obs beside them")
            screens = msg.arrays["screens"]
            self._check_screens(screens)
            stack = session.push_screens(screens, self.env, self.spec.history)
            return [Item(ident, rid, stack, m["session"], greedy, eps, v)]
        obs = msg.arrays.get("obs")
        s = self.spec
        if obs is None:
            raise ProtocolError("missing_array", "an act request carries obs (preprocessed stacks) or screens "
                                "(raw screens of a session's step)")
        if tuple(obs.shape[1:]) != (s.history, s.height, s.width):
            raise ProtocolError("bad_shape", f"obs must be (n, {s.history}, {s.height}, {s.width}) uint8, "
                                f"got {None if obs is None else tuple(obs.shape)}")
        if len(obs) < 1 or len(obs) > self.max_batch:
            raise ProtocolError("bad_shape", f"a request holds 1 to {self.max_batch} observations")
        if session is not None and len(obs) != 1:
            raise ProtocolError("bad_shape", "a session's request holds one observation")
        return [Item(ident, rid, o, m.get("session"), greedy, eps, v) for o in obs]

    def _check_screens(self, screens: np.ndarray) -> None:
        """Raw screens are (k, C, H, W): C 3 (RGB) or 1 (gray), H and W the game's screen."""
        c, h, w = screens.shape[1:]
        want = (self.spec.height * self.env.downsample, self.spec.width * self.env.downsample)
        if (h, w) != want or c not in (1, 3):
            raise ProtocolError("bad_shape", f"raw screens must be (k, 3 or 1, {want[0]}, {want[1]}), got "
                                f"{tuple(screens.shape)}")

    def _refuse(self, ident: bytes, e: ProtocolError, request_id: int | None, version: int) -> list:
        """Count a rejected request; the `error` that answers it, naming its request_id and kind
        when they could be read."""
        self.rejected(e.reason, str(e), ident[:32].hex())
        return encode("error", e.answer(request_id=request_id), version=version)
