"""Prioritized replay: the sum tree draws in proportion to priorities, priorities follow the TD
errors of the updates, bad priorities are refused and leave the tree as it was, and snapshots
keep them exactly."""
import numpy as np
import pytest

from common.devices import resolve
from feeding import Fed
from learner.algos.dqn.assembler import Assembler
from learner.algos.dqn.priorities import Priorities
from learner.algos.dqn.replay import ReplayMemory
from learner.algos.dqn.sumtree import SumTree
from protos.experience import ObsSpec

from test_replay import H, W, chunk


def test_the_tree_draws_each_slot_in_proportion_to_its_priority():
    tree = SumTree(5, block=4)  # 8 leaves: 3 of them padding, never drawn
    tree.set(np.arange(5), np.array([1.0, 2.0, 3.0, 4.0, 0.0]))
    rng = np.random.default_rng(0)
    drawn = np.concatenate([tree.sample(64, rng) for _ in range(2000)])
    freq = np.bincount(drawn, minlength=5) / len(drawn)
    assert freq[4] == 0 and drawn.max() < 5
    np.testing.assert_allclose(freq[:4], [0.1, 0.2, 0.3, 0.4], atol=0.006)


@pytest.mark.parametrize("block", [4, 64])
def test_the_tree_stays_exact_over_many_updates_and_the_last_value_of_a_slot_stands(block):
    tree, rng = SumTree(1000, block), np.random.default_rng(1)
    truth = np.zeros(1000)
    for _ in range(300):
        slots = rng.integers(0, 1000, 64)
        values = rng.random(64) * 10
        tree.set(slots, values)
        truth[slots] = values  # numpy keeps the last of repeated slots, as the tree must
    np.testing.assert_array_equal(tree.get(np.arange(1000)), truth)
    assert tree.total() == pytest.approx(truth.sum(), rel=1e-12)
    # every value in [0, total) finds the slot whose span holds it
    edges = np.concatenate([[0.0], np.cumsum(truth)])
    mass = rng.random(10_000) * tree.total()
    np.testing.assert_array_equal(tree.find(mass), np.searchsorted(edges, mass, side="right") - 1)


@pytest.mark.parametrize("bad", [np.array([1.0, np.nan]), np.array([1.0, np.inf]), np.array([1.0, 2.0, 3.0])],
                         ids=["nan", "inf", "length"])
def test_bad_td_errors_are_refused_counted_and_leave_the_tree_as_it_was(bad):
    pr = Priorities(8)
    for i in range(4):
        pr.added(i)
    assert pr.update(np.array([0, 1]), np.array([0.5, -2.0]), size=4)  # a TD error counts by its size
    before = np.concatenate([pr.tree.leaves, pr.tree.sums])
    assert not pr.update(np.array([2, 3]), bad, size=4)
    assert pr.refused == 1
    np.testing.assert_array_equal(np.concatenate([pr.tree.leaves, pr.tree.sums]), before)
    assert not pr.update(np.array([2, 9]), np.array([1.0, 1.0]), size=4)  # a slot outside the memory
    assert pr.refused == 2


def test_a_raw_priority_below_zero_is_refused_with_its_reason():
    assert "negative" in Priorities(8).check(np.array([0, 1]), np.array([-1.0, 1.0]), size=4)


def filled(prioritized=True, capacity=40):
    spec = ObsSpec(H, W, 2, 1, 3)
    replay = ReplayMemory(capacity, 2, (H, W), 1, seed=0, priorities=Priorities(capacity) if prioritized else None)
    fed = Fed(Assembler(replay, spec), spec)
    fed.add(chunk("a", 1, 0, True, list(range(1, 33)), [0] * 30, rewards=list(range(30))))
    return replay


def test_new_transitions_come_at_the_largest_priority_and_updates_steer_the_draws():
    replay = filled()
    batch = replay.sample(32)
    assert set(batch) >= {"indices", "weights"} and batch["weights"].max() == 1.0
    assert np.allclose(replay.priorities.tree.get(np.arange(30)), 1.0)  # none used yet: all the largest
    # one transition with a large TD error, the rest small: it is drawn far more often
    replay.update_priorities(np.arange(30), np.r_[np.full(29, 0.01), 10.0])
    drawn = np.concatenate([replay.sample(32)["indices"] for _ in range(200)])
    assert (drawn == 29).mean() > 0.5
    # and its importance weight is the smallest: it is drawn more than uniform, so it counts less
    batch = replay.sample(32)
    w = dict(zip(batch["indices"].tolist(), batch["weights"].tolist()))
    assert w[29] == min(w.values()) < 1.0
    # a transition added now has the largest priority seen (10 + eps), above all others
    replay.priorities.added(30)
    replay.priorities.flush()
    assert replay.priorities.tree.get([30])[0] == pytest.approx((10.0 + 1e-6) ** 0.6)


def test_a_snapshot_keeps_the_priorities_and_samples_alike_after_restoring():
    replay = filled()
    replay.update_priorities(np.arange(30), np.linspace(0, 3, 30))
    snap = replay.snapshot()
    fresh = filled()
    fresh.restore(snap)
    fresh.rng.bit_generator.state = replay.rng.bit_generator.state
    a, b = replay.sample(16), fresh.sample(16)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    # a snapshot of a uniform memory restores into a prioritized one: every transition at 1
    plain = filled(prioritized=False).snapshot()
    fresh.restore(plain)
    assert np.allclose(fresh.priorities.tree.get(np.arange(30)), 1.0)


@pytest.mark.parametrize("damage", ["nan", "negative", "length", "max"])
def test_a_snapshot_with_bad_priorities_is_refused_and_leaves_the_memory_untouched(damage):
    replay = filled()
    replay.update_priorities(np.arange(30), np.linspace(0, 3, 30))
    snap = dict(replay.snapshot())
    if damage == "max":
        snap["priority_max"] = np.array([np.inf])
    else:
        p = snap["priorities"].copy()
        if damage == "nan":
            p[3] = np.nan
        elif damage == "negative":
            p[3] = -1
        else:
            p = p[:-1]
        snap["priorities"] = p
    other = filled()
    before = np.concatenate([other.priorities.tree.leaves, other.priorities.tree.sums])
    with pytest.raises(ValueError):
        other.restore(snap)
    np.testing.assert_array_equal(np.concatenate([other.priorities.tree.leaves, other.priorities.tree.sums]), before)


def test_the_trainer_weights_its_loss_and_feeds_the_td_errors_back_as_priorities():
    """--dqn.prioritized in the trainer: the loss is weighted by the batch's importance weights
    (a prioritized update's loss differs from the uniform one's on the same draws), beta anneals,
    and the TD errors of each update become the priorities of the transitions it drew; with
    --dqn.replay_compress the same update trains from packed frames."""
    from common.config import Config
    from learner.algos.base import Progress
    from learner.algos.dqn.trainer import DQNTrainer
    from protos import decode, encode

    spec = ObsSpec(60, 80, 2, 1, 3)
    frames = np.random.default_rng(3).integers(0, 255, (22, 60, 80), dtype=np.uint8)
    meta = {"actor_id": "a", "episode_id": 1, "seq": 0, "first": True, "terminal": False, "truncated": False,
            "n_steps": 20, "policy_version": 0, "chunk": 0}
    rewards = np.linspace(-1, 1, 20).astype(np.float32)
    msg = decode(encode("experience", meta, {"frames": frames, "actions": np.arange(20, dtype=np.int32) % 3,
                                             "rewards": rewards, "raw_rewards": rewards}))
    net = {"arch": "mnih2013", "history": 2, "height": 60, "width": 80, "n_actions": 3}
    losses = {}
    for kind in ("uniform", "prioritized", "prioritized+zlib"):
        cfg = Config()
        cfg.dqn.learning_starts, cfg.dqn.replay_ratio, cfg.dqn.batch_size = 1, 0.0, 16
        cfg.dqn.prioritized = kind != "uniform"
        cfg.dqn.replay_compress = "zlib" if kind.endswith("zlib") else "none"
        trainer = DQNTrainer(cfg, net, spec, resolve(cfg.run.device))
        Fed(lambda c: trainer.ingest(c, Progress(0, 0, 0)), spec).add(msg)
        assert trainer.train(Progress(20, 20, 0))
        losses[kind] = trainer.metrics()["losses/td_loss"]
        if kind != "uniform":
            p = trainer.replay.priorities.tree.get(np.arange(20))
            assert len(set(np.round(p, 9))) > 3  # no longer all the same: each got its own TD error
            assert trainer.metrics()["replay/priority_beta"] == pytest.approx(0.4, abs=1e-3)
    assert losses["prioritized"] != pytest.approx(losses["uniform"], rel=1e-4)  # weighted, and other draws
    assert losses["prioritized+zlib"] == pytest.approx(losses["prioritized"], rel=1e-6)  # the same frames


# -- Ape-X: first priorities from the actors (--dqn.actor_priorities) -------------------------
def test_an_actors_priorities_are_its_one_step_td_errors():
    from actor.game import one_step_priorities

    q_taken, q_max, rewards = [1.0, 2.0, 0.5], [1.5, 2.5, 1.0], [0.0, 1.0, -1.0]
    # |r_t + 0.9 * max Q(s_t+1) - Q(s_t, a_t)|, the last step bootstrapped from the state after the chunk (4.0)
    want = [abs(0.0 + 0.9 * 2.5 - 1.0), abs(1.0 + 0.9 * 1.0 - 2.0), abs(-1.0 + 0.9 * 4.0 - 0.5)]
    np.testing.assert_allclose(one_step_priorities(q_taken, q_max, rewards, False, 4.0, 0.9), want, rtol=1e-6)
    # at a terminal state the last step has no future
    want[-1] = abs(-1.0 - 0.5)
    np.testing.assert_allclose(one_step_priorities(q_taken, q_max, rewards, True, 4.0, 0.9), want, rtol=1e-6)


def test_an_epsilon_greedy_policy_gives_q_values_when_priorities_are_asked_and_a_recurrent_one_refuses():
    from actor.policy import Policy

    net = {"arch": "mnih2013", "history": 2, "height": 60, "width": 80, "n_actions": 3, "head": "q"}
    p = Policy(net, seed=0, games=2)
    assert p.chunk_arrays(("frames", "actions", "rewards", "raw_rewards", "priorities"))[-1] == "priorities"
    p.act_all(np.zeros((2, 2, 60, 80), np.uint8))  # version -1: random actions, but the Q-values still come
    assert p.last_q.shape == (2, 3) and np.isfinite(p.last_q).all()
    assert p.state_value(np.zeros((2, 60, 80), np.uint8)) == pytest.approx(float(p.last_q[0].max()), rel=1e-5)
    lstm = Policy({**net, "head": "lstm_actor_critic", "lstm_size": 8}, seed=0)
    with pytest.raises(ValueError, match="priorities"):
        lstm.chunk_arrays(("frames", "actions", "rewards", "raw_rewards", "behaviour_logp", "lstm_h", "lstm_c",
                           "priorities"))


def test_transitions_come_in_at_their_actors_priority():
    spec = ObsSpec(H, W, 2, 1, 3)
    replay = ReplayMemory(40, 2, (H, W), 1, seed=0, priorities=Priorities(40))
    fed = Fed(Assembler(replay, spec), spec, arrays=("frames", "actions", "rewards", "raw_rewards", "priorities"))
    msg = chunk("a", 1, 0, True, list(range(1, 7)), [0, 1, 2, 0])
    given = np.array([0.0, 0.5, 2.0, 8.0], np.float32)
    from protos import decode, encode

    fed.add(decode(encode("experience", msg.meta, {**msg.arrays, "priorities": given})))
    replay.priorities.flush()
    np.testing.assert_allclose(replay.priorities.tree.get(np.arange(4)), (given + 1e-6) ** 0.6, rtol=1e-6)
    assert replay.priorities.from_actors == 4 and replay.priorities.max_priority == 1.0  # the largest seen is the learner's
