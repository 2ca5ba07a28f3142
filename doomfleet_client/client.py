"""PolicyClient: requests with timeouts and retries over a DEALER socket (the "lazy pirate"
pattern: a request without a reply in time closes the socket, opens a fresh one and sends
again, so a restarted server is found again)."""
from __future__ import annotations

import itertools
import os
import uuid

import numpy as np
import zmq

from protos import ProtocolError, decode, encode
from protos.messages import Limits


class PolicyServerError(RuntimeError):
    """The policy service could not answer; the message says what to check. `reason` is the
    server's tag (protos/PROTOCOL.md, "Reason tags") when it refused the request, else None."""

    def __init__(self, message: str, reason: str | None = None):
        super().__init__(message)
        self.reason = reason


class PolicyClient:
    def __init__(self, address: str, timeout_s: float = 5.0, retries: int = 2, context: zmq.Context | None = None,
                 keys: str | None = None, server_key: str = "learner.key"):
        """`keys`: this client's CURVE key folder (OUT/client1 from `doomfleet keys OUT`) for a
        learner started with --service.keys; `server_key`: the file in it with the server's
        public key, learner.key for a learner's policy port, policy.key for `doomfleet serve
        --keys OUT/policy`."""
        self.address, self.timeout_ms, self.retries = address, int(timeout_s * 1000), retries
        self._curve = _load_keys(keys, server_key) if keys else None
        self._ctx = context or zmq.Context.instance()
        self._ids = itertools.count(1)
        self._sock = None
        self._info = None
        self.limits = Limits(max_message_bytes=64 << 20, max_array_bytes=64 << 20)

    def _connect(self) -> None:
        self._sock = self._ctx.socket(zmq.DEALER)
        self._sock.setsockopt(zmq.LINGER, 0)
        self._sock.setsockopt(zmq.IDENTITY, f"client-{os.getpid()}-{uuid.uuid4().hex[:8]}".encode())
        if self._curve is not None:
            self._sock.curve_publickey, self._sock.curve_secretkey, self._sock.curve_serverkey = self._curve
        self._sock.connect(self.address)

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close(linger=0)
            self._sock = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def request(self, kind: str, meta: dict, arrays=None, expect=("act_result",)):
        """Send one request and wait for its reply: retried `retries` times after a timeout;
        an `error` reply raises PolicyServerError with the server's reason."""
        rid = next(self._ids)
        # uncompressed: on a LAN lz4 saves ~10% of a frame stack and costs more time than that
        frames = encode(kind, dict(meta, request_id=rid), arrays, compress=False)
        for attempt in range(self.retries + 1):
            if self._sock is None:
                self._connect()
            try:
                self._sock.send_multipart(frames, zmq.NOBLOCK)  # queued until connected
            except zmq.Again:
                pass  # the queue is full: wait as for a reply, then retry on a fresh socket
            while self._sock.poll(self.timeout_ms, zmq.POLLIN):
                try:
                    msg = decode(self._sock.recv_multipart(), self.limits, expect=(*expect, "error"))
                except ProtocolError as e:
                    raise PolicyServerError(f"{self.address} answered with a malformed message: {e}") from None
                if msg.meta.get("request_id") not in (rid, None):
                    continue  # a late reply to an earlier, retried request
                if msg.kind == "error":
                    raise PolicyServerError(f"{self.address} refused the request: {msg.meta['reason']}: "
                                            f"{msg.meta['detail']}", msg.meta["reason"])
                return msg
            self.close()  # no reply: a fresh socket for the next try (the server may have restarted)
        raise PolicyServerError(f"no reply from {self.address} after {self.retries + 1} tries of "
                                f"{self.timeout_ms / 1000:g} s: is the learner or `doomfleet serve` running there?")

    # -- the API -----------------------------------------------------------------------------
    def info(self) -> dict:
        """algo, version, spec (history, height, width, frames_per_step, n_actions),
        action_names, net, env (the preprocessing settings), max_batch."""
        m = dict(self.request("policy_info_request", {}, expect=("policy_info",)).meta)
        m.pop("request_id", None)
        self._info = m
        return m

    def _spec(self) -> dict:
        return (self._info or self.info())["spec"]

    @staticmethod
    def _result(msg, i: int) -> dict:
        a = msg.arrays
        out = {"action": int(a["actions"][i]), "version": msg.meta["version"], "batch": msg.meta["batch"]}
        for k in ("q", "probs"):
            if k in a:
                out[k] = a[k][i]
        if "value" in a:
            out["value"] = float(a["value"][i])
        return out

    def act(self, obs: np.ndarray, epsilon: float = 0.0, greedy: bool = False) -> dict:
        """The action for one preprocessed observation (history, h, w) uint8, with its
        Q-values (DQN) or probabilities and value (A3C). A recurrent policy starts from a
        fresh LSTM state: use a session to carry it."""
        return self.act_batch(np.asarray(obs)[None], epsilon, greedy)[0]

    def act_batch(self, obs: np.ndarray, epsilon: float = 0.0, greedy: bool = False) -> list:
        obs = _uint8(obs, 4, "observations (n, history, h, w)")
        msg = self.request("act", _flags(epsilon, greedy), {"obs": obs})
        return [self._result(msg, i) for i in range(len(obs))]

    def session(self, name: str | None = None) -> "Session":
        return Session(self, name or uuid.uuid4().hex)

    def reset(self, session: "Session | str") -> None:
        """Forget a session on the server: its next request starts a new episode."""
        name = session.name if isinstance(session, Session) else session
        self.request("session_reset", {"session": name}, expect=("policy_info",))


class Session:
    """One episode stream: the server keeps its LSTM state and, for raw screens, its
    preprocessing and history stack."""

    def __init__(self, client: PolicyClient, name: str):
        self.client, self.name = client, name
        self._reset = True

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        try:
            self.client.reset(self)
        except PolicyServerError:
            pass

    def reset(self) -> None:
        """A new episode: the next request starts from a fresh state and an empty stack."""
        self._reset = True

    def act(self, screens_or_obs: np.ndarray, epsilon: float = 0.0, greedy: bool = False) -> dict:
        """Raw ViZDoom screens: one screen buffer as the game gives it ((3, H, W) CRCGCB,
        (H, W, 3) RGB24 or (H, W) GRAY8), or a list / array of a step's screens; the server
        preprocesses them as an actor would and pushes them onto the session's stack (a new
        stack is filled with its first frame). A preprocessed (history, h, w) stack is taken
        as it is."""
        spec = self.client._spec()
        meta = dict(_flags(epsilon, greedy), session=self.name, reset=self._reset)
        x = np.asarray(screens_or_obs)
        if x.shape == (spec["history"], spec["height"], spec["width"]):
            arrays = {"obs": _uint8(x[None], 4, "an observation")}
        else:
            arrays = {"screens": planar_screens(x)}
        msg = self.client.request("act", meta, arrays)
        self._reset = False
        return self.client._result(msg, 0)


def _load_keys(folder: str, server_key: str) -> tuple:
    """(public, secret, server public) from a client key folder."""
    from common.security import KeysError, client_keys  # zmq only: the client stays light

    try:
        k = client_keys(folder, server_key)
    except KeysError as e:
        raise PolicyServerError(str(e)) from None
    return k.public, k.secret, k.server


def planar_screens(x) -> np.ndarray:
    """ViZDoom screen buffers -> (k, C, H, W) uint8 with C = 3 (RGB planes) or 1 (gray)."""
    x = np.asarray(x)
    if x.dtype != np.uint8:
        raise ValueError(f"screens must be uint8 as ViZDoom gives them, not {x.dtype}")
    if x.ndim == 2:  # one GRAY8 screen
        return np.ascontiguousarray(x[None, None])
    if x.ndim == 3 and x.shape[0] == 3:  # one CRCGCB screen
        return np.ascontiguousarray(x[None])
    if x.ndim == 3 and x.shape[2] == 3:  # one RGB24 screen
        return np.ascontiguousarray(x.transpose(2, 0, 1)[None])
    if x.ndim == 3:  # several GRAY8 screens
        return np.ascontiguousarray(x[:, None])
    if x.ndim == 4 and x.shape[1] in (1, 3):
        return np.ascontiguousarray(x)
    if x.ndim == 4 and x.shape[3] == 3:
        return np.ascontiguousarray(x.transpose(0, 3, 1, 2))
    raise ValueError(f"cannot read screens of shape {x.shape}: give ViZDoom's CRCGCB, RGB24 or GRAY8 buffers")


def _uint8(x, ndim: int, what: str) -> np.ndarray:
    x = np.asarray(x)
    if x.dtype != np.uint8 or x.ndim != ndim:
        raise ValueError(f"{what} must be a uint8 array of {ndim} dimensions, got {x.dtype} {x.shape}")
    return np.ascontiguousarray(x)


def _flags(epsilon: float, greedy: bool) -> dict:
    meta = {}
    if epsilon:
        meta["epsilon"] = float(epsilon)
    if greedy:
        meta["greedy"] = True
    return meta
