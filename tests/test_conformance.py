"""The wire contract as a stranger reads it: an actor and a policy client written from
protos/PROTOCOL.md alone, against a real learner and a real `doomfleet serve`.

This file imports nothing of the project, only pyzmq, msgpack, lz4 and numpy, as a developer of
another language would work. Every answer checked here is one the document promises; every
error's reason must be a tag of the document's table.
"""
import glob
import os
import re
import signal
import subprocess
import sys

import lz4.block
import msgpack
import numpy as np
import pytest
import zmq
from conftest import wait_until

pytestmark = pytest.mark.slow

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
DOC = os.path.join(ROOT, "protos", "PROTOCOL.md")
V = 3
WELCOME = {"actor_id", "run_id", "algo", "settings", "net", "ports", "version", "credit_upto"}
SETTINGS = {"version", "env", "steps_per_message", "send_window", "seed", "actor_seed", "game_timeout_s", "games",
            "priority_gamma", "arrays"}
ENV = {"scenario", "screen", "downsample", "grayscale", "delta_frames", "history", "action_repeat", "frame_skip",
       "first_stack", "max_episode_frames", "reward_clip", "reward_scale", "ammo_cost", "buttons"}


def documented_reasons() -> set:
    text = open(DOC).read()
    table = text[text.index("## Reason tags"):]
    table = table[:table.index("\n## ", 5)]
    return set(re.findall(r"^\| `([a-z_]+)` \|", table, re.M))


REASONS = documented_reasons()


# -- the codec ("Header") ---------------------------------------------------------------------
def pack(kind, meta, arrays=None, version=V, compress=True):
    descs, frames = [], []
    for name, a in (arrays or {}).items():
        a = np.ascontiguousarray(a)
        raw = a.tobytes()
        codec, data = "raw", raw
        if compress and raw:  # an empty array goes raw
            packed = lz4.block.compress(raw, store_size=False)
            if len(packed) < len(raw):
                codec, data = "lz4", packed
        descs.append([name, a.dtype.name, list(a.shape), codec])
        frames.append(data)
    header = {"p": "doomfleet", "v": version, "kind": kind, "meta": meta, "arrays": descs}
    return [msgpack.packb(header, use_bin_type=True)] + frames


def unpack(frames):
    header = msgpack.unpackb(frames[0], raw=False)
    arrays = {}
    for (name, dtype, shape, codec), data in zip(header["arrays"], frames[1:]):
        size = int(np.prod(shape)) * np.dtype(dtype).itemsize
        if codec == "lz4":
            data = lz4.block.decompress(data, uncompressed_size=size)
        arrays[name] = np.frombuffer(data, dtype).reshape(shape)
    return header["kind"], header["meta"], arrays, header["v"]


def dealer(ctx, port, identity=None):
    s = ctx.socket(zmq.DEALER)
    if identity:
        s.setsockopt(zmq.IDENTITY, identity.encode())
    s.setsockopt(zmq.LINGER, 0)
    s.setsockopt(zmq.IMMEDIATE, 1)
    s.connect(f"tcp://127.0.0.1:{port}")
    return s


def receive(sock, kinds, timeout_s=10.0, seen=None):
    """The next message of one of `kinds`; others go to `seen`."""
    def one_of_kinds():
        if not sock.poll(100):
            return None
        kind, meta, arrays, v = unpack(sock.recv_multipart())
        if kind in kinds:
            return kind, meta, arrays, v
        if seen is not None:
            seen.append((kind, meta))
        return None

    return wait_until(one_of_kinds, timeout_s, f"a message of {kinds}", every=0)


def send_when_connected(sock, frames, timeout_s=20.0):
    wait_until(lambda: sock.poll(100, zmq.POLLOUT), timeout_s, "a connection to send on", every=0)
    sock.send_multipart(frames)


# -- what an actor computes ("What an actor computes") -------------------------------------
def preprocess(screen, f):
    """CRCGCB (3, H, W) -> (H/f, W/f): the block mean over channels, rounded half up."""
    c, h, w = screen.shape
    total = screen.astype(np.int64).reshape(c, h // f, f, w // f, f).sum(axis=(0, 2, 4))
    n = f * f * c
    return ((total + n // 2) // n).astype(np.uint8)


def conv_relu(x, w, b, stride):
    k = w.shape[2]
    patches = np.lib.stride_tricks.sliding_window_view(x, (k, k), axis=(1, 2))[:, ::stride, ::stride]
    return np.maximum(np.einsum("chwij,ocij->ohw", patches, w, optimize=True) + b[:, None, None], 0)


def trunk(weights, net, obs):
    x = obs.astype(np.float32) / 255.0
    if net.get("normalize_input", False):
        var = np.maximum(weights["trunk.norm.var"], 0)
        x = np.clip((x - weights["trunk.norm.mean"]) / np.sqrt(var + 1e-5), -5, 5)
    strides = {"mnih2013": [4, 2], "nature": [4, 2, 1]}[net["arch"]]
    for i, s in enumerate(strides):
        x = conv_relu(x, weights[f"trunk.conv.{2 * i}.weight"], weights[f"trunk.conv.{2 * i}.bias"], s)
    x = x.reshape(-1)  # channel, row, column order
    return np.maximum(weights["trunk.fc.0.weight"] @ x + weights["trunk.fc.0.bias"], 0)


def q_values(weights, net, obs):
    x = trunk(weights, net, obs)
    if net["head"] == "q":
        return weights["head.weight"] @ x + weights["head.bias"]
    a = weights["advantage.weight"] @ x + weights["advantage.bias"]
    return weights["value.weight"] @ x + weights["value.bias"] + a - a.mean()


def lstm_step(weights, net, obs, h, c):
    x = trunk(weights, net, obs)
    z = weights["lstm.weight_ih"] @ x + weights["lstm.bias_ih"] + weights["lstm.weight_hh"] @ h + weights["lstm.bias_hh"]
    i, f, g, o = np.split(z, 4)  # input, forget, cell, output
    sig = lambda v: 1 / (1 + np.exp(-v))  # noqa: E731
    c = sig(f) * c + sig(i) * np.tanh(g)
    h = sig(o) * np.tanh(c)
    logits = weights["policy.weight"] @ h + weights["policy.bias"]
    p = np.exp(logits - logits.max())
    return p / p.sum(), float((weights["value.weight"] @ h + weights["value.bias"])[0]), h, c


# -- processes --------------------------------------------------------------------------------
def start(cmd, log_path):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen(cmd, cwd=ROOT, stdout=open(log_path, "w"), stderr=subprocess.STDOUT, env=env)


def finish(proc, log_path):
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return open(log_path).read()


LEARNER = [sys.executable, "-m", "learner", "--env.scenario", "basic", "--env.max_episode_frames", "0",
           "--dqn.learning_starts", "40", "--dqn.batch_size", "8", "--run.publish_interval_s", "0.1",
           "--run.evaluate", "false", "--run.progress_interval_s", "0.5"]


class Stranger:
    """An actor, from the document: a DEALER whose identity is its id, and a PUSH."""

    def __init__(self, ctx, port, actor_id):
        self.id, self.port = actor_id, port
        self.control = dealer(ctx, port, actor_id)
        self.push = ctx.socket(zmq.PUSH)
        self.push.setsockopt(zmq.LINGER, 0)
        self.push.setsockopt(zmq.IMMEDIATE, 1)
        self.next_chunk, self.upto, self.seen, self.pending = 0, 0, [], 0

    def hello(self, version=V):
        meta = {"actor_id": self.id, "host": "stranger", "pid": os.getpid(), "role": "actor"}
        if version == 3:
            meta["next_chunk"] = self.next_chunk
        send_when_connected(self.control, pack("hello", meta, version=version))
        _, welcome, _, v = receive(self.control, ("welcome", "error"))
        assert v == version, "answered in the version it was asked in"
        if version == 3:
            self.upto = welcome["credit_upto"]
            self.push.connect(f"tcp://127.0.0.1:{welcome['ports']['experience']}")
        return welcome

    def chunk(self, meta, arrays, number=None, version=V, compress=True):
        meta = {"actor_id": self.id, **meta}
        if version != 2:
            meta["chunk"] = self.next_chunk if number is None else number
        if number is None:
            self.next_chunk += 1
        self.pending += 1
        send_when_connected(self.push, pack("experience", meta, arrays, version=version, compress=compress))
        return meta.get("chunk")

    def answer(self, timeout_s=10.0):
        """The credit for a chunk, and the error beside it (or None): the error comes first."""
        error = None
        while True:
            kind, meta, _, _ = receive(self.control, ("credit", "error"), timeout_s, self.seen)
            if kind == "error":
                error = meta
                continue
            if "upto" in meta:
                self.upto = meta["upto"]
            self.pending -= 1
            return meta, error


def episode(spec, rng, steps, first=True, terminal=True, seq=0, episode_id=2**64 - 5):
    """A chunk's meta and arrays of `steps` steps, laid out as "Frame layout" says."""
    h, k = spec["history"], spec["frames_per_step"]
    n_frames = h * first + k * (steps - terminal)
    arrays = {"frames": rng.integers(0, 256, (n_frames, spec["height"], spec["width"]), dtype=np.uint8),
              "actions": rng.integers(0, spec["n_actions"], steps).astype(np.int32),
              "rewards": -np.ones(steps, np.float32), "raw_rewards": -np.ones(steps, np.float32)}
    meta = {"episode_id": episode_id, "seq": seq, "first": first, "terminal": terminal, "truncated": False,
            "n_steps": steps, "policy_version": 0}
    if terminal:
        meta["episode"] = {"score": -float(steps), "raw_score": -float(steps), "steps": steps, "frames": steps * 6,
                           "kills": 0}
    return meta, arrays


def test_a_strangers_actor_and_client_work_from_the_document(tmp_path, base_port):
    ctx = zmq.Context()
    log = str(tmp_path / "learner.log")
    learner = start([*LEARNER, "--run.run_root", str(tmp_path), "--service.port", str(base_port)], log)
    try:
        actor = Stranger(ctx, base_port, "stranger-1")
        welcome = actor.hello()
        assert set(welcome) == WELCOME, "the welcome holds what the document lists, no more"
        assert set(welcome["settings"]) == SETTINGS and set(welcome["settings"]["env"]) == ENV
        window, net = welcome["settings"]["send_window"], welcome["net"]
        per_message = welcome["settings"]["steps_per_message"]
        assert welcome["settings"]["arrays"] == ["frames", "actions", "rewards", "raw_rewards"]  # a DQN learner's
        assert actor.upto == window  # next_chunk 0 + send_window
        # each actor id a seed of its own (settings.actor_seed), the same for a hello said again
        other = Stranger(ctx, base_port, "stranger-2")
        seed = other.hello()["settings"]["actor_seed"]
        assert seed != welcome["settings"]["actor_seed"] and other.hello()["settings"]["actor_seed"] == seed
        late = Stranger(ctx, base_port, "stranger-3")
        late.next_chunk = 5  # it streamed to an earlier start of this learner: it keeps the seed it had then
        assert "actor_seed" not in late.hello()["settings"]

        # an idle learner publishes nothing: a joiner asks for its first copy
        sub = ctx.socket(zmq.SUB)
        sub.setsockopt(zmq.SUBSCRIBE, b"")
        sub.connect(f"tcp://127.0.0.1:{base_port + 2}")
        assert not sub.poll(1500), "weights broadcast by a learner that did not change them"
        actor.control.send_multipart(pack("weights_request", {"actor_id": actor.id, "have_version": 0}))
        _, wmeta, weights, _ = receive(actor.control, ("weights",))
        assert wmeta["net"] == net

        # the network as the document describes it, against the learner's policy service
        client = dealer(ctx, base_port + 3)
        send_when_connected(client, pack("policy_info_request", {"request_id": 1}))
        _, info, _, _ = receive(client, ("policy_info",))
        spec = info["spec"]
        assert (spec["screen_height"], spec["screen_width"]) == (spec["height"] * 2, spec["width"] * 2)
        rng = np.random.default_rng(0)
        obs = rng.integers(0, 256, (2, spec["history"], spec["height"], spec["width"]), dtype=np.uint8)
        client.send_multipart(pack("act", {"request_id": 2}, {"obs": obs}))
        _, res, arrays, _ = receive(client, ("act_result",))
        assert res["request_id"] == 2 and res["version"] == wmeta["version"]
        for i in range(2):
            np.testing.assert_allclose(arrays["q"][i], q_values(weights, net, obs[i]), rtol=1e-4, atol=1e-5)
            assert arrays["actions"][i] == int(np.argmax(q_values(weights, net, obs[i])))

        # streaming: numbered chunks under the credit grant; each read chunk moves the grant
        meta, arr = episode(spec, rng, 4, terminal=False, episode_id=2**64 - 1)  # any uint64 is an id
        c = actor.chunk(meta, arr)
        credit, error = actor.answer()
        assert error is None and credit["upto"] == c + 1 + window
        for e in range(8):  # episodes of two 4-step chunks and a terminal one-step chunk (0 frames, sent raw)
            plan = [(4, e > 0, False, 0), (4, False, False, 1), (1, False, True, 2)][0 if e > 0 else 1:]
            for steps, first, terminal, seq in plan:
                while actor.pending >= window:
                    assert actor.answer()[1] is None
                actor.chunk(*episode(spec, rng, steps, first, terminal, seq, episode_id=2**64 - 1 - e))
        while actor.pending:
            assert actor.answer()[1] is None
        beat = {"actor_id": actor.id, "frames": 1000, "episodes": 8, "version": 1, "dropped": 0}

        def newer_announced() -> bool:  # trained on the stranger's chunks: a newer version is announced
            actor.control.send_multipart(pack("heartbeat", beat))
            _, status, _, _ = receive(actor.control, ("status",))
            assert status["registered"] and status["credit_upto"] == actor.upto
            return status["version"] > wmeta["version"]

        wait_until(newer_announced, 30, "an update from the stranger's experience (a newer version announced)")

        # every invalid chunk is answered: a credit, and an error naming the chunk
        base = episode(spec, rng, 2, terminal=False)
        nan = np.array([np.nan, 0], np.float32)
        cases = [  # (the reason the document gives, how the chunk is spoiled)
            ("wrong_version", lambda m, a: (m, a, 99)),
            ("bad_dtype", lambda m, a: (m, {**a, "actions": a["actions"].astype(np.int64)}, V)),
            ("bad_shape", lambda m, a: (m, {**a, "actions": a["actions"][:1]}, V)),
            ("bad_shape", lambda m, a: (m, {**a, "frames": a["frames"][:-1]}, V)),
            ("bad_field", lambda m, a: ({**m, "first": 1}, a, V)),
            ("bad_field", lambda m, a: ({**m, "terminal": True, "truncated": True}, a, V)),
            ("bad_field", lambda m, a: ({**m, "n_steps": 0}, {**a, "actions": a["actions"][:0],
                                                           "rewards": a["rewards"][:0],
                                                           "raw_rewards": a["raw_rewards"][:0]}, V)),
            ("unknown_field", lambda m, a: ({**m, "colour": "red"}, a, V)),
            ("bad_game", lambda m, a: ({**m, "game": welcome["settings"]["games"]}, a, V)),  # games are 0..games-1
            ("missing_field", lambda m, a: ({k: v for k, v in m.items() if k != "seq"}, a, V)),
            ("missing_array", lambda m, a: (m, {k: v for k, v in a.items() if k != "raw_rewards"}, V)),
            ("unknown_array", lambda m, a: (m, {**a, "extra": np.zeros(2, np.float32)}, V)),
            ("bad_value", lambda m, a: (m, {**a, "actions": np.full(2, 99, np.int32)}, V)),
            ("bad_value", lambda m, a: (m, {**a, "rewards": nan}, V)),
            ("unknown_array", lambda m, a: (m, {**a, "behaviour_logp": np.full(2, -0.5, np.float32)}, V)),
            ("unknown_array", lambda m, a: (m, {**a, "lstm_h": np.zeros((1, 4), np.float32)}, V)),  # not A3C's learner
            # whatever is wrong inside the header, a sender that can be named is answered
            ("bad_field", lambda m, a: ({**m, "episode": {1: 2}}, a, V)),  # a key that is not a string
            ("bad_field", lambda m, a: ({**m, "episode": {"t": msgpack.ExtType(1, b"x")}}, a, V)),
            ("bad_field", lambda m, a: ({**m, "episode": {"t": msgpack.Timestamp(1)}}, a, V)),
            ("bad_field", lambda m, a: ({**m, "episode": {f"k{i}": i for i in range(5000)}}, a, V)),
            ("bad_field", lambda m, a: ({**m, "episode": {"note": "x" * 5000}}, a, V)),
            ("bad_field", lambda m, a: ({**m, "episode": {"k": list(range(5000))}}, a, V)),
            ("bad_field", lambda m, a: ({**m, "n_steps": per_message + 1},  # more than settings.steps_per_message
                                        {**a, "actions": np.zeros(per_message + 1, np.int32),
                                         "rewards": np.zeros(per_message + 1, np.float32),
                                         "raw_rewards": np.zeros(per_message + 1, np.float32)}, V)),
            ("bad_value", lambda m, a: (m, {**a, "raw_rewards": nan}, V)),  # raw_rewards too must be finite
        ]
        for reason, make in cases:
            m, a, version = make(*base)
            c = actor.chunk(m, a, version=version)
            credit, error = actor.answer()
            assert error is not None, f"no error for a chunk that should be refused with {reason}: {m}"
            assert error["reason"] == reason and reason in REASONS, (reason, error)
            assert error["kind"] == "experience" and error["chunk"] == c and error["detail"]
            assert credit["upto"] == c + 1 + window
        # frames the descriptors do not match; lz4 on an empty array (a terminal one-step chunk)
        frames = pack("experience", {"actor_id": actor.id, **base[0], "chunk": actor.next_chunk}, base[1])
        spoiled = {"frame_count": frames + [b""]}
        m, a = episode(spec, rng, 1, first=False, terminal=True, seq=1)
        empty = pack("experience", {"actor_id": actor.id, **m, "chunk": actor.next_chunk + 1}, a)
        header = msgpack.unpackb(empty[0], raw=False)
        header["arrays"][0][3] = "lz4"
        spoiled["bad_codec"] = [msgpack.packb(header, use_bin_type=True), b"\x00"] + empty[2:]
        for reason, frames in spoiled.items():
            actor.next_chunk += 1
            actor.pending += 1
            actor.push.send_multipart(frames)
            assert actor.answer()[1]["reason"] == reason
        # a chunk that lz4 does not decompress, one that does not continue the episode
        frames = pack("experience", {"actor_id": actor.id, **base[0], "chunk": actor.next_chunk}, base[1])
        frames[1] = b"\x00" * 9
        actor.next_chunk += 1
        actor.pending += 1
        actor.push.send_multipart(frames)
        assert actor.answer()[1]["reason"] in ("bad_payload", "bad_codec")
        m, a = episode(spec, rng, 2, first=False, terminal=False, seq=7)
        actor.chunk(m, a)
        assert actor.answer()[1]["reason"] == "bad_sequence"
        # over the window: dropped, answered with the grant as it was
        upto = actor.upto
        actor.chunk(*base, number=upto + 5)
        credit, error = actor.answer()
        assert error["reason"] == "over_window" and credit["upto"] == upto
        # a number already read: never applied again
        actor.chunk(*base, number=actor.next_chunk - 1)
        credit, error = actor.answer()
        assert error["reason"] == "repeated_chunk" and credit["upto"] == upto
        # weights newer than the learner's own are taken (at lag 0), not refused
        m, a = episode(spec, rng, 2, terminal=True)
        actor.chunk({**m, "policy_version": 10**12}, a)
        assert actor.answer()[1] is None
        # a meta that is not a map names no one: counted, and answered to nobody
        actor.push.send_multipart([msgpack.packb({"p": "doomfleet", "v": V, "kind": "experience", "meta": [1],
                                                  "arrays": []})])
        assert not actor.control.poll(1000), "an answer to a chunk whose sender cannot be read"

        # an actor id that never said hello is refused, in this (non-CURVE) mode too
        ghost = Stranger(ctx, base_port, "ghost-1")
        send_when_connected(ghost.control, pack("heartbeat", {**beat, "actor_id": "ghost-1"}))
        _, status, _, _ = receive(ghost.control, ("status",))
        assert status["registered"] is False and status["credit_upto"] == 0
        ghost.push.connect(f"tcp://127.0.0.1:{base_port + 1}")
        ghost.chunk(*episode(spec, rng, 2, terminal=False))
        _, error, _, _ = receive(ghost.control, ("error", "credit"))
        assert error["reason"] == "unregistered"
        # a control message whose actor_id is not its DEALER identity
        ghost.control.send_multipart(pack("heartbeat", {**beat, "actor_id": "someone-else"}))
        _, error, _, _ = receive(ghost.control, ("error",))
        assert error["reason"] == "bad_identity" and error["kind"] == "heartbeat"
        # weights only for a registered actor; only actors say hello
        ghost.control.send_multipart(pack("weights_request", {"actor_id": "ghost-1", "have_version": 0}))
        _, error, _, _ = receive(ghost.control, ("error", "weights"))
        assert error["reason"] == "unregistered" and error["kind"] == "weights_request"
        ghost.control.send_multipart(pack("hello", {"actor_id": "ghost-1", "host": "h", "pid": 1, "role": "learner",
                                                    "next_chunk": 0}))
        _, error, _, _ = receive(ghost.control, ("error", "welcome"))
        assert error["reason"] == "bad_field" and error["kind"] == "hello"
        ghost.control.send_multipart(pack("hello", {"actor_id": "ghost-1", "host": "h", "pid": 1, "role": "actor",
                                                    "next_chunk": 2**64 - 1}))  # its grants would not fit a uint64
        _, error, _, _ = receive(ghost.control, ("error", "welcome"))
        assert error["reason"] == "bad_field" and "next_chunk" in error["detail"]
        # a header the control socket cannot read is still answered (by the ROUTER identity)
        ghost.control.send_multipart([msgpack.packb({"p": "doomfleet", "v": V, "kind": "heartbeat", "meta": [1],
                                                     "arrays": []})])
        _, error, _, _ = receive(ghost.control, ("error",))
        assert error["reason"] == "bad_header"

        # version 2, read for one release and answered in kind
        old = Stranger(ctx, base_port, "old-peer")
        w2 = old.hello(version=2)
        assert "settings" in w2
        old.push.connect(f"tcp://127.0.0.1:{base_port + 1}")
        old.chunk(*episode(spec, rng, 2, terminal=False), version=2)
        kind, credit, _, v = receive(old.control, ("credit",))
        assert v == 2 and credit == {"n": 1}
        old.control.send_multipart(pack("weights_request", {"actor_id": "old-peer", "have_version": 0}, version=2))
        assert receive(old.control, ("weights",))[3] == 2

        # the policy service's errors: the tag alone, and the request_id whenever it was readable
        client.send_multipart(pack("act", {"request_id": 77}, {"obs": obs[:, :2]}))
        _, error, _, _ = receive(client, ("error",))
        assert error["reason"] == "bad_shape" and error["request_id"] == 77 and error["kind"] == "act"
        client.send_multipart(pack("act", {"request_id": 78, "colour": "red"}, {"obs": obs}))
        _, error, _, _ = receive(client, ("error",))
        assert error["reason"] == "unknown_field" and error["request_id"] == 78
        client.send_multipart(pack("act", {"request_id": 79}, {"obs": obs}, version=99))
        _, error, _, _ = receive(client, ("error",))
        assert error["reason"] == "wrong_version" and error["request_id"] == 79
        client.send_multipart(pack("act", {"request_id": 80}))
        _, error, _, _ = receive(client, ("error",))
        assert error["reason"] == "missing_array" and error["request_id"] == 80
        for kind, meta in actor.seen + ghost.seen:
            assert kind != "error" or meta["reason"] in REASONS, meta
    finally:
        out = finish(learner, log)
    assert "Traceback" not in out, out[-3000:]

    # a real `doomfleet serve` of the run's checkpoint: raw screens preprocessed as documented
    ckpt = sorted(glob.glob(str(tmp_path / "*" / "checkpoints" / "*.pt")))
    assert ckpt, out[-2000:]
    serve_log = str(tmp_path / "serve.log")
    serve = start([sys.executable, "-m", "doomfleet", "serve", ckpt[-1], "--port", str(base_port + 3)], serve_log)
    try:
        client = dealer(ctx, base_port + 3)
        send_when_connected(client, pack("policy_info_request", {"request_id": 5}), timeout_s=60)
        _, info, _, _ = receive(client, ("policy_info",), timeout_s=60)
        spec = info["spec"]
        screen = rng.integers(0, 256, (3, spec["screen_height"], spec["screen_width"]), dtype=np.uint8)
        frame = preprocess(screen, info["env"]["downsample"])
        client.send_multipart(pack("act", {"request_id": 6, "session": "s", "reset": True}, {"screens": screen[None]}))
        _, from_screens, a1, _ = receive(client, ("act_result",))
        stack = np.stack([frame] * spec["history"])[None]  # a new session's stack: its first frame
        client.send_multipart(pack("act", {"request_id": 7}, {"obs": stack}))
        _, from_obs, a2, _ = receive(client, ("act_result",))
        assert (from_screens["request_id"], from_obs["request_id"]) == (6, 7)
        np.testing.assert_array_equal(a1["q"], a2["q"])
        client.send_multipart(pack("act", {"request_id": 8, "session": "s"}, {"screens": screen[None, :, :10]}))
        _, error, _, _ = receive(client, ("error",))
        assert error["reason"] == "bad_shape" and error["request_id"] == 8
    finally:
        finish(serve, serve_log)
        ctx.destroy(linger=0)


def test_input_statistics_as_the_document_describes_them_are_the_ones_served(tmp_path, base_port):
    """--dqn.normalize_input: once the learner has trained on a stranger's chunks its weights
    carry the statistics, and the document's normalization gives its policy service's Q-values."""
    ctx = zmq.Context()
    log = str(tmp_path / "learner.log")
    learner = start([*LEARNER, "--dqn.normalize_input", "true", "--run.run_root", str(tmp_path),
                     "--service.port", str(base_port)], log)
    try:
        actor = Stranger(ctx, base_port, "stranger-norm")
        welcome = actor.hello()
        net, window = welcome["net"], welcome["settings"]["send_window"]
        assert net["normalize_input"] is True
        client = dealer(ctx, base_port + 3)
        send_when_connected(client, pack("policy_info_request", {"request_id": 1}))
        _, info, _, _ = receive(client, ("policy_info",))
        spec, rng = info["spec"], np.random.default_rng(3)
        for e in range(12):
            while actor.pending >= window:
                assert actor.answer()[1] is None
            actor.chunk(*episode(spec, rng, 8, episode_id=e))
        while actor.pending:
            assert actor.answer()[1] is None

        def same_trained_weights():  # the same weights in the weights message and behind the service's answer
            actor.control.send_multipart(pack("weights_request", {"actor_id": actor.id, "have_version": 0}))
            _, wmeta, weights, _ = receive(actor.control, ("weights",))
            obs = rng.integers(0, 256, (2, spec["history"], spec["height"], spec["width"]), dtype=np.uint8)
            client.send_multipart(pack("act", {"request_id": 2}, {"obs": obs}))
            _, res, arrays, _ = receive(client, ("act_result",))
            return (weights, obs, arrays) if wmeta["version"] > 0 and res["version"] == wmeta["version"] else None

        weights, obs, arrays = wait_until(same_trained_weights, 30, "an update from the stranger's chunks, the "
                                          "same weights sent and served")
        assert weights["trunk.norm.count"] > 0 and not np.allclose(weights["trunk.norm.var"], 1.0)
        for i in range(2):
            np.testing.assert_allclose(arrays["q"][i], q_values(weights, net, obs[i]), rtol=1e-4, atol=1e-4)
    finally:
        out = finish(learner, log)
        ctx.destroy(linger=0)
    assert "Traceback" not in out, out[-3000:]


def test_the_lstm_the_document_describes_is_the_one_served(tmp_path, base_port):
    """An A3C learner's weights and its policy service's answers over two steps of a session:
    the document's gate order and state carrying give the same probabilities and values."""
    ctx = zmq.Context()
    log = str(tmp_path / "learner.log")
    learner = start([*LEARNER, "--run.algo", "a3c", "--a3c.lstm_size", "16", "--run.run_root", str(tmp_path),
                     "--service.port", str(base_port)], log)
    try:
        actor = Stranger(ctx, base_port, "stranger-a3c")
        net = actor.hello()["net"]
        assert net["head"] == "lstm_actor_critic" and net["lstm_size"] == 16
        actor.control.send_multipart(pack("weights_request", {"actor_id": actor.id, "have_version": 0}))
        _, _, weights, _ = receive(actor.control, ("weights",))
        client = dealer(ctx, base_port + 3)
        rng = np.random.default_rng(1)
        h = c = np.zeros(16, np.float32)
        for step in range(2):
            obs = rng.integers(0, 256, (1, net["history"], net["height"], net["width"]), dtype=np.uint8)
            send_when_connected(client, pack("act", {"request_id": step, "session": "s", "reset": step == 0,
                                                     "greedy": True}, {"obs": obs}))
            _, _, got, _ = receive(client, ("act_result",))
            probs, value, h, c = lstm_step(weights, net, obs[0], h, c)
            np.testing.assert_allclose(got["probs"][0], probs, rtol=1e-4, atol=1e-6)
            np.testing.assert_allclose(got["value"][0], value, rtol=1e-4, atol=1e-5)
            assert got["actions"][0] == int(np.argmax(probs))
    finally:
        out = finish(learner, log)
        ctx.destroy(linger=0)
    assert "Traceback" not in out, out[-3000:]
