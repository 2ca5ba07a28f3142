"""Experience read and decoded off the learner's loop (--service.decode_threads): several
actors' chunks, sent interleaved, all reach the replay, each actor's in the order it sent them
(the gate refuses a chunk number below one already read, so a reordering would show as a
refusal), and a malformed message is refused and counted as in the loop."""
import numpy as np
import pytest
import zmq

from common.config import Config
from protos import decode, encode
from protos.codec import sender_of
from conftest import wait_until
from test_service import dealer, hello, running

ACTORS, CHUNKS, STEPS = 3, 12, 8


def experience(actor: str, number: int, rng) -> list:
    first = number == 0
    meta = {"actor_id": actor, "episode_id": 100 + int(actor.rsplit("-", 1)[1]), "seq": number, "first": first, "terminal": False,
            "truncated": False, "n_steps": STEPS, "policy_version": 0, "chunk": number}
    return encode("experience", meta, {"frames": rng.integers(0, 255, (6 * first + 6 * STEPS, 60, 80), dtype=np.uint8),
                                        "actions": rng.integers(0, 3, STEPS).astype(np.int32),
                                        "rewards": np.zeros(STEPS, np.float32), "raw_rewards": np.zeros(STEPS, np.float32)})


@pytest.fixture(params=[0, 1, 3], ids=lambda n: f"decode_threads={n}")
def learner(request, tmp_path, base_port):
    cfg = Config()
    cfg.env.scenario = "basic"
    cfg.service.port, cfg.service.decode_threads = base_port, request.param
    cfg.dqn.learning_starts = 10**9  # collection only: the replay is what is checked
    cfg.run.send_window = 64  # every chunk may be in flight at once
    cfg.run.total_observations = 10**9
    for ln in running(cfg, tmp_path):
        yield ln
    assert ln.wire.intake is None or not any(th.is_alive() for th in ln.wire.intake._threads)


def test_interleaved_actors_reach_the_replay_whole_and_each_in_order(learner, base_port):
    ctx = zmq.Context()
    try:
        pushes = []
        for i in range(ACTORS):
            name = f"actor-{i}"
            hello(dealer(ctx, base_port, name.encode()), name)
            push = ctx.socket(zmq.PUSH)
            push.setsockopt(zmq.LINGER, 0)
            push.connect(f"tcp://127.0.0.1:{base_port + 1}")
            pushes.append(push)
        rng = np.random.default_rng(0)
        for n in range(CHUNKS):
            for i, push in enumerate(pushes):
                push.send_multipart(experience(f"actor-{i}", n, rng))
        pushes[0].send_multipart([b"\xc1 not a header"])
        total = ACTORS * CHUNKS * STEPS
        wait_until(lambda: learner.c.observations == total and learner.rejected.total == 1, 30,
                   f"{total} observations and one rejection (so far {learner.c.observations}, "
                   f"{dict(learner.rejected.counts)})")
        assert dict(learner.rejected.counts) == {"bad_header": 1}  # nothing refused for its order
        replay = learner.replay
        assert len(replay) == total
        # the gate assigned each actor's game an episode id; its steps came in the order sent
        origins = replay.origins[:total]
        for episode in np.unique(origins[:, 0]):
            steps = origins[origins[:, 0] == episode, 1]
            assert np.array_equal(steps, np.arange(len(steps))), episode
        assert len(np.unique(origins[:, 0])) == ACTORS
    finally:
        ctx.destroy(linger=0)


def test_a_senders_id_is_read_from_the_header_alone():
    frames = experience("actor-9", 0, np.random.default_rng(1))
    assert sender_of(frames[0]) == "actor-9"
    assert sender_of(b"\xc1garbage") == "" and sender_of(encode("heartbeat", {"actor_id": 5, "frames": 0,
                                                                         "episodes": 0, "version": 0, "dropped": 0})[0]) == ""
    assert decode(frames).meta["actor_id"] == "actor-9"
