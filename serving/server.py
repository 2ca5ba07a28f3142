"""The policy server: answers `act` requests with a policy's actions, on a ROUTER socket.

It runs beside the learner (port P+3, the latest weights, swapped in at every broadcast; see
serving/hook.py) or alone from a checkpoint (`doomfleet serve`). Requests that arrive together are answered by one
forward pass (dynamic batching, as SEED RL and TorchBeast do): the server takes every request
already queued, then waits for the other clients active in the last second, at most
`max_wait_ms` after the first request and up to `max_batch` observations. A lone client never
waits.

Sessions (named by the client) keep what a policy needs between calls: the LSTM state of a
recurrent policy, and for raw screens the preprocessing state and history stack, exactly as an
actor keeps them. Idle sessions are freed after `session_timeout_s`; at most `max_sessions`
are kept (the longest idle goes first). A malformed request gets an `error` reply.
"""
from __future__ import annotations

import collections
import dataclasses
import logging
import threading
import time

import numpy as np
import torch
import zmq

from common.acting import acting_for
from common.config import EnvConfig, PolicyConfig
from common.logs import Rejections
from common.networks import build_network
from common.preprocess import FramePreprocessor
from common.scenario import obs_spec
from protos import PROTOCOL_VERSION, ProtocolError, decode, encode
from protos.messages import Limits

log = logging.getLogger("policy")

REQUESTS = ("policy_info_request", "act", "session_reset")


@dataclasses.dataclass
class Session:
    seen: float
    state: tuple | None = None  # LSTM (h, c), each (1, size)
    stack: collections.deque | None = None  # raw input: the newest `history` frames
    pre: FramePreprocessor | None = None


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


class PolicyServer:
    def __init__(self, env: EnvConfig, algo: str, net: dict, action_names: list, cfg: PolicyConfig | None = None,
                 seed: int = 0, device: torch.device | None = None):
        """device: where the forward passes run (the learner's --run.device beside a learner,
        `doomfleet serve --device` alone); the CPU by default."""
        cfg = cfg or PolicyConfig()
        self.device = torch.device("cpu") if device is None else device
        self.env, self.algo, self.net, self.action_names = env, algo, dict(net), list(action_names)
        self.spec = obs_spec(env)
        self.max_batch, self.max_wait = cfg.max_batch, cfg.max_wait_ms / 1000.0
        self.session_timeout_s, self.max_sessions = cfg.session_timeout_s, cfg.max_sessions
        self.dynamic_batching = cfg.batching
        self.acting = acting_for(self.net, seed)  # one rule, one random stream; models swap under it
        self.model = None
        self.version = self._model_version = 0
        self._pending = None
        self.sessions: collections.OrderedDict = collections.OrderedDict()
        self.rejected = Rejections(log, "policy request")
        self.answered = self.batches = 0
        self._lock = threading.Lock()
        self.limits = Limits(max_message_bytes=cfg.max_message_mb << 20, max_array_bytes=cfg.max_message_mb << 20)

    # -- weights --------------------------------------------------------------------------
    def set_weights(self, version: int, state_dict: dict) -> None:
        """New weights, from any thread: copied now (on their own device: a GPU learner's stay on
        the GPU), loaded into a model when the next request needs them (a learner broadcasting
        twice a second pays only for the copy)."""
        copy = {k: v.detach().clone() for k, v in state_dict.items()}
        with self._lock:
            self._pending, self.version = copy, version

    def _current(self):
        with self._lock:
            pending, version = self._pending, self.version
            self._pending = None
        if pending is not None:
            model = build_network(self.net).to(self.device).eval()
            model.load_state_dict(pending)
            self.model, self._model_version = model, version
            self.acting.model = model
        return self.model, self._model_version

    # -- requests -------------------------------------------------------------------------
    def info(self) -> dict:
        s = self.spec
        return {"algo": self.algo, "version": self.version, "net": self.net, "action_names": self.action_names,
                "spec": {"history": s.history, "height": s.height, "width": s.width,
                         "frames_per_step": s.frames_per_step, "n_actions": s.n_actions,
                         "screen_height": s.height * self.env.downsample, "screen_width": s.width * self.env.downsample},
                "env": dataclasses.asdict(self.env), "max_batch": self.max_batch}

    def _session(self, name: str, now: float) -> Session:
        s = self.sessions.get(name)
        if s is not None and now - s.seen > self.session_timeout_s:
            s = None  # idle too long: expired, whether or not the sweep has run
        if s is None:
            s = self.sessions[name] = Session(seen=now)
            while len(self.sessions) > self.max_sessions:
                self.sessions.popitem(last=False)
        self.sessions.move_to_end(name)
        s.seen = now
        return s

    def expire(self, now: float) -> int:
        old = [k for k, s in self.sessions.items() if now - s.seen > self.session_timeout_s]
        for k in old:
            del self.sessions[k]
        return len(old)

    def _raw_stack(self, session: Session, screens: np.ndarray) -> np.ndarray:
        """Preprocess raw screens (k, C, H, W) as an actor does and push them onto the
        session's stack; a new stack is filled with its first frame."""
        c, h, w = screens.shape[1:]
        want = (self.spec.height * self.env.downsample, self.spec.width * self.env.downsample)
        if (h, w) != want or c not in (1, 3):
            raise ProtocolError("bad_shape", f"raw screens must be (k, 3 or 1, {want[0]}, {want[1]}), got "
                                f"{tuple(screens.shape)}")
        if session.pre is None:
            session.pre = FramePreprocessor(self.env.downsample, self.env.delta_frames, planar=True, gray=False)
            session.stack = collections.deque(maxlen=self.spec.history)
        frames = session.pre(screens if c == 3 else np.repeat(screens, 3, axis=1))
        if not session.stack:
            session.stack.extend([frames[0]] * (self.spec.history - len(frames)))
        session.stack.extend(frames)
        return np.stack(session.stack)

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
                self.sessions.pop(m["session"], None)
                return [], [(ident, encode("policy_info", dict(self.info(), request_id=rid), version=v))]
            if self.model is None and self._pending is None:
                raise ProtocolError("no_weights", "the server has no weights yet; try again shortly")
            session = self._session(m["session"], now) if m.get("session") else None
            if m.get("reset") and session is not None:
                session.state = session.stack = session.pre = None
            greedy, eps = bool(m.get("greedy", False)), float(m.get("epsilon", 0.0))
            if not 0.0 <= eps <= 1.0:
                raise ProtocolError("bad_value", f"epsilon must be in [0, 1], got {eps}")
            if "screens" in msg.arrays:
                if session is None:
                    raise ProtocolError("missing_field", "raw screens need a session (their history is kept there)")
                if "obs" in msg.arrays or not 1 <= len(msg.arrays["screens"]) <= 64:
                    raise ProtocolError("bad_shape", "send 1 to 64 raw screens, and no obs beside them")
                stack = self._raw_stack(session, msg.arrays["screens"])
                return [Item(ident, rid, stack, m["session"], greedy, eps, v)], []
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
            return [Item(ident, rid, o, m.get("session"), greedy, eps, v) for o in obs], []
        except ProtocolError as e:
            e.kind = msg.kind
            return [], [(ident, self._refuse(ident, e, rid, v))]

    def _refuse(self, ident: bytes, e: ProtocolError, request_id: int | None, version: int) -> list:
        """Count a rejected request; the `error` that answers it, naming its request_id and kind
        when they could be read."""
        self.rejected(e.reason, str(e), ident[:32].hex())
        return encode("error", e.answer(request_id=request_id), version=version)

    # -- the batched forward pass -----------------------------------------------------------
    def forward(self, items: list, now: float) -> list:
        """One forward pass for all items; returns (ident, reply frames) per request."""
        _, version = self._current()
        stacks = np.stack([it.stack for it in items])
        state = None
        with torch.inference_mode():
            if self.acting.recurrent:  # each session's LSTM state; a fresh one for the rest
                state = self.acting.initial_state(len(items))
                for i, it in enumerate(items):
                    s = self.sessions.get(it.session) if it.session else None
                    if s is not None and s.state is not None:
                        state[0][i], state[1][i] = s.state[0][0], s.state[1][0]
            step = self.acting.step(stacks, state, epsilon=np.array([it.epsilon for it in items]),
                                    greedy=np.array([it.greedy for it in items]))
            if step.state is not None:
                h, c = step.state
                for i, it in enumerate(items):
                    s = self.sessions.get(it.session) if it.session else None
                    if s is not None:
                        s.state = (h[i:i + 1].clone(), c[i:i + 1].clone())
        out = {"actions": step.actions.astype(np.int32), **step.outputs}
        self.batches += 1
        self.answered += len(items)
        replies, start = [], 0
        while start < len(items):  # consecutive items of one request go back together
            end = start + 1
            while end < len(items) and items[end].ident == items[start].ident and \
                    items[end].request_id == items[start].request_id:
                end += 1
            arrays = {k: v[start:end] for k, v in out.items()}
            replies.append((items[start].ident, encode("act_result", {
                "request_id": items[start].request_id, "version": version, "algo": self.algo,
                "batch": len(items)}, arrays, compress=False, version=items[start].version)))  # lz4 costs more than it saves here
            start = end
        return replies

    # -- the loop -------------------------------------------------------------------------
    def serve(self, sock: zmq.Socket, should_stop=lambda: False) -> None:
        dynamic_batching = self.dynamic_batching
        poller = zmq.Poller()
        poller.register(sock, zmq.POLLIN)
        last_expiry = time.monotonic()
        active: dict = {}  # client identity -> when it last sent a request
        while not should_stop():
            now = time.monotonic()
            if now - last_expiry > 1.0:
                self.expire(now)
                last_expiry = now
            if not poller.poll(100):
                continue
            items, first, senders = [], time.monotonic(), set()
            while True:
                while sock.poll(0, zmq.POLLIN) and len(items) < self.max_batch and (dynamic_batching or not items):
                    frames = sock.recv_multipart()
                    if len(frames) < 2:
                        self.rejected("empty", "no message after the identity")
                        continue
                    now = time.monotonic()
                    active[frames[0]] = now
                    senders.add(frames[0])
                    new, replies = self.parse(frames[0], frames[1:], now)
                    items += new
                    for ident, body in replies:
                        _send(sock, ident, body)
                if not dynamic_batching or len(items) >= self.max_batch:
                    break
                if len(active) > 4 * self.max_batch:  # forget clients gone quiet
                    cutoff = time.monotonic() - 1.0
                    active = {k: t for k, t in active.items() if t > cutoff}
                cutoff = time.monotonic() - 1.0
                if not any(t > cutoff for k, t in active.items() if k not in senders):
                    break  # every recently active client is in this batch: waiting gains nothing
                left = self.max_wait - (time.monotonic() - first)
                if left <= 0 or not sock.poll(max(1, int(left * 1000)), zmq.POLLIN):
                    break
            if items:
                for ident, body in self.forward(items, time.monotonic()):
                    _send(sock, ident, body)


def _send(sock: zmq.Socket, ident: bytes, body: list) -> None:
    try:
        sock.send_multipart([ident] + body, zmq.NOBLOCK)
    except zmq.ZMQError:
        pass  # the client is gone or its queue is full: it retries
