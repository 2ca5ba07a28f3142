"""A real actor process joined to a hostile learner, written here: garbage on the weights
subscription and as control replies (random bytes, truncated frames, wrong versions, shapes and
dtypes, huge declared sizes, lz4 bombs, weights for another network or holding NaN). The actor
stays up with flat memory, never acts with any of those weights, counts each rejection in its
heartbeats, and still takes the next valid weights."""
import dataclasses
import subprocess
import sys
import time

import numpy as np
import pytest
import torch
import zmq
from conftest import wait_until
from hostile import junk, variants
from procs import actor_workers, memory_kb

from common.config import Config
from common.networks import build_network, to_arrays
from common.scenario import obs_spec
from protos import ProtocolError, decode, encode

pytestmark = pytest.mark.slow


class HostileLearner:
    """Speaks just enough of the protocol to keep one actor playing: welcome, status, credits."""

    def __init__(self):
        cfg = Config()
        cfg.env.scenario, cfg.env.max_episode_frames = "basic", 0
        spec = obs_spec(cfg.env)
        self.cfg = cfg
        self.net = {"arch": cfg.net.arch, "head": "q", "history": spec.history, "height": spec.height, "width": spec.width,
                    "n_actions": spec.n_actions}
        self.ctx = zmq.Context()
        self.router = self.ctx.socket(zmq.ROUTER)
        self.pull = self.ctx.socket(zmq.PULL)
        self.pub = self.ctx.socket(zmq.PUB)
        for s in (self.router, self.pull, self.pub):
            s.setsockopt(zmq.LINGER, 0)
        # each on a port of its own: the actor is told the control port, the welcome the others
        self.port, self.experience_port, self.weights_port = (
            s.bind_to_random_port("tcp://127.0.0.1") for s in (self.router, self.pull, self.pub))
        self.ident = None
        self.beat: dict = {}
        self.beats = 0  # heartbeats read
        self.chunks = 0
        self.latest = 0  # the version the status replies announce
        self.redirect = None  # a welcome's redirect (a learner group's rank 0 sends one)

    def weights(self, version: int, net: dict | None = None, poison: bool = False) -> list:
        torch.manual_seed(version)
        arrays = to_arrays(build_network(net or self.net))
        if poison:
            arrays[next(iter(arrays))][...] = np.nan
        return encode("weights", {"version": version, "epsilon": 0.0, "global_frames": 0, "algo": "dqn",
                                  "net": net or self.net}, arrays)

    def pump(self, seconds: float, on_request=None) -> None:
        """Serve the actor for `seconds` (the fake learner's loop, not a wait for anything)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if self.router.poll(20):
                ident, *body = self.router.recv_multipart()
                msg = decode(body)
                if msg.kind == "hello":
                    self.ident = ident
                    self.router.send_multipart([ident] + encode("welcome", {
                        "actor_id": msg.meta["actor_id"], "run_id": "hostile", "algo": "dqn",
                        "settings": {"version": 1, "env": dataclasses.asdict(self.cfg.env), "steps_per_message": 8,
                                     "send_window": 2, "seed": 1, "game_timeout_s": 30.0},
                        "net": self.net, "version": 0,
                        "ports": {"experience": self.experience_port, "weights": self.weights_port},
                        **({"redirect": self.redirect} if self.redirect else {})}))
                elif msg.kind == "heartbeat":
                    self.beat, self.beats = msg.meta, self.beats + 1
                    self.router.send_multipart([ident] + encode("status", {
                        "registered": True, "version": self.latest, "epsilon": 0.0, "global_frames": 0, "stop": False,
                        "credit_upto": self.chunks + 2}))
                elif msg.kind == "weights_request" and on_request:
                    self.router.send_multipart([ident] + on_request())
            while self.pull.poll(0):
                try:
                    m = decode(self.pull.recv_multipart())
                    self.chunks += 1
                    self.router.send_multipart([m.meta["actor_id"].encode()] + encode("credit", {"upto": self.chunks + 2}))
                except ProtocolError:
                    pass

    def serve_until(self, cond, timeout: float, what: str, on_request=None, broadcast=None) -> None:
        """Serve the actor, half a second at a time, until cond() holds (failing the test, naming
        what never happened, after timeout); broadcast: frames published before each half second."""
        def turn() -> bool:
            if cond():
                return True
            if broadcast is not None:
                self.pub.send_multipart(broadcast)
            self.pump(0.5, on_request)
            return cond()

        wait_until(turn, timeout, what, every=0)

    def close(self):
        self.ctx.destroy(linger=0)


def actor_of(fake: HostileLearner) -> subprocess.Popen:
    """`doomfleet actor` with one worker, given the fake learner's address (its stderr kept)."""
    return subprocess.Popen([sys.executable, "-m", "actor", "--learner", f"tcp://127.0.0.1:{fake.port}",
                             "--workers", "1"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def stop_actor(actors: subprocess.Popen, fake: HostileLearner) -> str:
    """Stop the actor and the fake learner; the actor's stderr ("" if it had to be killed)."""
    actors.terminate()
    try:
        _, err = actors.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        actors.kill()
        err = ""
    fake.close()
    return err


def test_an_actor_survives_a_hostile_learner_and_takes_only_valid_weights():
    fake = HostileLearner()
    actors = actor_of(fake)
    try:
        good = fake.weights(1)
        fake.latest = 1
        # (a heartbeat can report the weights before the first chunk arrives: a game that starts
        # slowly, as the first one in a fresh checkout does, plays after the weights came)
        fake.serve_until(lambda: fake.beat.get("version") == 1 and fake.chunks > 0, 90,
                         "the actor to join and take valid weights", on_request=lambda: good, broadcast=good)
        (worker,) = actor_workers(actors.pid)
        rss0 = memory_kb(worker)["rss"]
        rng = np.random.default_rng(0)
        valid_v5 = fake.weights(5)
        bad = [f for _, f in variants(valid_v5, wrong_kind="experience")]
        bad += [fake.weights(5, poison=True), fake.weights(5, net=dict(fake.net, n_actions=fake.net["n_actions"] + 1))]
        bad += [junk(rng) for _ in range(20)]
        fake.latest = 5  # announce v5, so the actor asks for it: every answer it gets is hostile
        served = iter(bad * 2)
        replies = 0

        def hostile_reply():
            nonlocal replies
            replies += 1
            return next(served, bad[0])

        rejected0 = fake.beat.get("rejected", 0)
        for frames in bad:
            fake.pub.send_multipart(frames)
            if fake.ident is not None:
                fake.router.send_multipart([fake.ident] + frames)  # the same garbage as control replies
            fake.pump(0.1, on_request=hostile_reply)
        # Two heartbeats after the last of them: the actor sends one a second, each after reading
        # every message waiting for it, so the second comes from an actor that has read them all and
        # had every chance to take those weights or to die of them (a worker gone ends the wait).
        beats = fake.beats
        fake.serve_until(lambda: actor_workers(actors.pid) != [worker] or fake.beats >= beats + 2, 30,
                         "two heartbeats after the hostile messages", on_request=hostile_reply)
        assert actors.poll() is None and actor_workers(actors.pid) == [worker], "the actor process died"
        assert fake.beat["version"] == 1, "the actor took hostile weights"
        assert memory_kb(worker)["rss"] - rss0 < 50_000
        # each control reply is read and rejected; broadcasts the actor skips for a newer one are not
        assert fake.beat["rejected"] - rejected0 >= len(bad), (fake.beat, len(bad))
        chunks = fake.chunks
        fake.latest = 7
        good7 = fake.weights(7)
        fake.serve_until(lambda: fake.beat.get("version") == 7, 30, "the actor to take the next valid weights (v7)",
                         on_request=lambda: good7, broadcast=good7)
        assert fake.chunks > chunks, "the actor no longer works"
    finally:
        err = stop_actor(actors, fake)
    assert "Traceback" not in err, err[-3000:]
    assert "rejected message from learner" in err


def test_an_actor_that_cannot_use_the_learners_network_says_so_and_is_not_restarted():
    """A worker's own exit code reaches its supervisor: one whose game does not fit the learner's
    network (CONFIG_EXIT) is not started again, and `doomfleet actor` exits 1 (an orchestrator
    sees a failure, not a run that ended)."""
    learner = HostileLearner()
    learner.net = dict(learner.net, n_actions=99)  # a network for another game
    actor = subprocess.Popen([sys.executable, "-m", "actor", "--learner", f"tcp://127.0.0.1:{learner.port}",
                              "--workers", "1"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        learner.serve_until(lambda: actor.poll() is not None, 90,
                            "the supervisor to exit (did it keep restarting a worker that cannot run?)")
        out = actor.stdout.read()
    finally:
        if actor.poll() is None:
            actor.kill()
            actor.wait()
        learner.close()
    assert actor.returncode == 1, out[-3000:]
    assert "the learner's network expects" in out and "not restarting" in out and "restarting (" not in out, out[-3000:]


def test_an_actor_redirected_where_it_cannot_connect_stays_and_plays():
    """A welcome's redirect (a learner group's placing) to an address ZeroMQ refuses: the actor
    says so, keeps its link to this learner and plays with this welcome."""
    fake = HostileLearner()
    fake.redirect = "tcp://no such host:5555"  # tcp://HOST:PORT in form, refused by libzmq's connect
    actors = actor_of(fake)
    try:
        good = fake.weights(1)
        fake.latest = 1
        fake.serve_until(lambda: fake.chunks > 0 or actors.poll() is not None, 90, "the actor to stay and play",
                         on_request=lambda: good, broadcast=good)
        assert fake.chunks > 0 and actors.poll() is None, "the actor did not stay and play"
    finally:
        err = stop_actor(actors, fake)
    assert "Traceback" not in err, err[-3000:]
    assert "cannot connect to" in err and "it stays" in err, err[-3000:]
