"""A3C rollouts: stacks rebuilt from frames sent once, exact recomputation of the actor's
probabilities (and the update's metric of their distance), terminal vs truncated bootstrap,
lag filtering, and the update itself."""
import dataclasses

import numpy as np
import pytest
import torch

from actor.env import DoomEnv
from actor.policy import Policy
from common.devices import resolve
from common.config import EnvConfig
from learner.algos.a3c.config import A3CConfig
from common.networks import to_arrays
from learner.algos.a3c.trainer import A3C
from feeding import RECURRENT, Fed
from learner.algos.a3c.rollouts import RolloutAssembler
from protos import ProtocolError
from rollouts import NET, chunk, learner_spec, random_rollouts



@pytest.fixture
def learner():
    cfg = A3CConfig(lstm_size=32, lr=1e-3, exact_recompute=True)  # the actor's numbers, bit for bit
    return A3C(cfg, NET, budget=10_000)


def play(env, policy, steps):
    """What an A3C actor records for one rollout (starting an episode)."""
    policy.begin_episode()
    frames = [env.reset()]
    h, c = policy.state_arrays()
    actions, logps, stacks = [], [], []
    for _ in range(steps):
        stacks.append(env.stack)
        a, lp = policy.act(env.stack)
        r = env.step(a)
        actions.append(a)
        logps.append(lp)
        frames.append(r.frames)
        if r.terminal:
            break
    return np.concatenate(frames), actions, logps, h, c, r, stacks


def test_learner_recomputes_exactly_the_probabilities_the_actor_acted_with(learner):
    env = DoomEnv(EnvConfig(scenario="basic", max_episode_frames=0, frame_skip=4), seed=3)
    policy = Policy(dict(NET, head="lstm_actor_critic", lstm_size=32), seed=0)
    policy.load(1, to_arrays(learner.model))  # the same weights on both sides
    try:
        frames, actions, logps, h, c, last, stacks = play(env, policy, 5)
    finally:
        env.close()
    spec = dataclasses.replace(env.obs_spec(), lstm_layers=1, lstm_size=32)
    assembler = Fed(RolloutAssembler(spec), spec, RECURRENT)
    rollout = assembler.add(chunk("a", 1, 0, True, frames, actions, logps, h, c, terminal=last.terminal))
    assert np.array_equal(rollout.states[:len(actions)], np.stack(stacks))  # the stacks the actor saw
    with torch.no_grad():
        logits, _ = learner.recompute(rollout)
        recomputed = torch.log_softmax(logits, -1).gather(1, torch.tensor(actions)[:, None]).squeeze(1)
    assert recomputed.numpy().tolist() == np.asarray(logps, np.float32).tolist()  # bit for bit
    # the update's metric of how far apart the two policies are: an actor that thought its
    # actions e times less likely than the learner does is 1 apart; this one 0
    doubting = dataclasses.replace(rollout, behaviour_logp=rollout.behaviour_logp - 1.0)
    assert torch.allclose(learner.losses([doubting])["log_ratio"], torch.ones(len(actions)), atol=1e-5)
    metrics = learner.update(rollout, 0)
    assert metrics["offpolicy/log_ratio_abs"] == metrics["offpolicy/log_ratio_max"] == 0.0


def test_games_of_one_actor_are_separate_streams_recomputed_as_the_batched_actor_acted(learner):
    """An actor of 2 games steps both through one forward pass; their chunks, interleaved under
    one actor id, are two episode streams, each recomputed from its own frames and LSTM state
    (up to the last bits: a batch of 2 rounds differently from the learner's batch of 1)."""
    cfg = EnvConfig(scenario="defend_the_center", max_episode_frames=0, frame_skip=4)  # no episode ends in 6 steps
    envs = [DoomEnv(cfg, seed=3), DoomEnv(cfg, seed=4)]
    policy = Policy(dict(NET, head="lstm_actor_critic", lstm_size=32), seed=0, games=2)
    policy.load(1, to_arrays(learner.model))
    spec = dataclasses.replace(envs[0].obs_spec(), lstm_layers=1, lstm_size=32)
    asm = Fed(RolloutAssembler(spec), spec, RECURRENT)
    log = {g: {"frames": [env.reset()], "actions": [], "logp": [], "state": policy.state_arrays(g)}
           for g, env in enumerate(envs)}
    try:
        for rollout in range(2):  # two 3-step rollouts of each game: the second continues the first
            for _ in range(3):
                actions, logps = policy.act_all(np.stack([env.stack for env in envs]))
                for g, env in enumerate(envs):
                    r = env.step(int(actions[g]))
                    assert not r.terminal
                    log[g]["frames"].append(r.frames)
                    log[g]["actions"].append(int(actions[g]))
                    log[g]["logp"].append(float(logps[g]))
            for g in (1, 0):  # interleaved, under one actor id
                x = log[g]
                got = asm.add(chunk("a", 10 + g, rollout, rollout == 0, np.concatenate(x["frames"]), x["actions"],
                                    x["logp"], *x["state"], game=g))
                with torch.no_grad():
                    logits, _ = learner.recompute(got)
                    again = torch.log_softmax(logits, -1).gather(1, torch.tensor(x["actions"])[:, None])[:, 0]
                np.testing.assert_allclose(again.numpy(), x["logp"], rtol=0, atol=1e-5)
                log[g] = {"frames": [], "actions": [], "logp": [], "state": policy.state_arrays(g)}
        assert {k[1] for k in asm.open} == {0, 1} and len(asm.open) == 2
    finally:
        for env in envs:
            env.close()
    policy.begin_episode(1)  # a new episode of game 1 leaves game 0's state alone
    assert not policy.state_arrays(1)[0].any() and policy.state_arrays(0)[0].any()


def test_second_rollout_continues_from_the_previous_frames_and_the_sent_state(learner):
    asm = Fed(RolloutAssembler(learner_spec()), learner_spec(), RECURRENT)
    rng = np.random.default_rng(0)
    f0 = rng.integers(0, 255, (6 + 6 * 2, 60, 80), dtype=np.uint8)
    f1 = rng.integers(0, 255, (6 * 2, 60, 80), dtype=np.uint8)
    z = np.zeros((1, 32), np.float32)
    r0 = asm.add(chunk("a", 1, 0, True, f0, [0, 1], [-1.0, -1.0], z, z))
    h1 = np.full((1, 32), 0.5, np.float32)
    r1 = asm.add(chunk("a", 1, 1, False, f1, [2, 0], [-1.0, -1.0], h1, h1, truncated=True))
    assert r0.states.shape == (3, 6, 60, 80) and r1.states.shape == (3, 6, 60, 80)
    assert np.array_equal(r1.states[0], f0[-6:])  # the state before the rollout came with the last chunk
    assert np.array_equal(r1.states[2], f1[-6:])  # truncated: the state after it, for the bootstrap
    assert np.array_equal(r1.lstm_h, h1)
    with pytest.raises(ProtocolError, match="bad_sequence"):  # the episode is over
        asm.add(chunk("a", 1, 2, False, f1, [2, 0], [-1.0, -1.0], h1, h1))
    with pytest.raises(ProtocolError, match="lstm_h"):
        bad = chunk("b", 2, 0, True, f0, [0, 1], [-1.0, -1.0], z, z)
        del bad.arrays["lstm_h"]
        asm.add(bad)


def test_terminal_rollout_has_no_state_after_it_and_no_bootstrap(learner):
    asm = Fed(RolloutAssembler(learner_spec()), learner_spec(), RECURRENT)
    rng = np.random.default_rng(1)
    z = np.zeros((1, 32), np.float32)
    frames = rng.integers(0, 255, (6 + 6 * 1, 60, 80), dtype=np.uint8)  # 2 steps, the last terminal
    r = asm.add(chunk("a", 1, 0, True, frames, [0, 1], [-1.0, -1.0], z, z, terminal=True))
    assert r.states.shape[0] == 2 and r.terminal
    out = learner.update(r, observations=0)
    assert all(np.isfinite(v) for v in out.values())
    assert learner.updates == 1


@pytest.mark.parametrize("correction", ["none", "vtrace"])
def test_an_update_moves_the_policy_towards_a_rewarded_action(correction):
    torch.manual_seed(0)
    a3c = A3C(A3CConfig(lstm_size=32, lr=1e-3, correction=correction, entropy_beta=0.0), NET, budget=10**9)
    asm = Fed(RolloutAssembler(learner_spec()), learner_spec(), RECURRENT)
    rng = np.random.default_rng(2)
    frames = rng.integers(0, 255, (6 + 6 * 4, 60, 80), dtype=np.uint8)  # terminal: none after the last step
    z = np.zeros((1, 32), np.float32)
    msg = chunk("a", 1, 0, True, frames, [2] * 5, [np.log(1 / 3)] * 5, z, z, terminal=True)
    msg.arrays["rewards"] = np.ones(5, np.float32)
    rollout = asm.add(msg)
    with torch.no_grad():
        before = torch.softmax(a3c.recompute(rollout)[0], -1)[:, 2].mean()
    for _ in range(20):
        a3c.update(rollout, 0)
    with torch.no_grad():
        after = torch.softmax(a3c.recompute(rollout)[0], -1)[:, 2].mean()
    assert after > before


def test_rollouts_older_than_the_maximum_lag_are_refused():
    a3c = A3C(A3CConfig(lstm_size=32, max_policy_lag=3), NET, budget=100)
    r = type("R", (), {"policy_version": 10})()
    assert a3c.fresh_enough(r, version=13) and not a3c.fresh_enough(r, version=14)
    assert A3C(A3CConfig(lstm_size=32), NET, budget=100).fresh_enough(r, version=10**6)


@pytest.mark.parametrize("correction", ["none", "vtrace"])
def test_a_batch_of_rollouts_is_the_sum_of_its_rollouts(correction):
    """--a3c.batch_rollouts: rollouts of different lengths (one ends in a terminal) padded into
    one forward pass give each rollout's own numbers, and the loss is the sum of theirs."""
    a3c = A3C(A3CConfig(lstm_size=32, correction=correction), NET, budget=100)
    rollouts = random_rollouts(Fed(RolloutAssembler(learner_spec()), learner_spec(), RECURRENT), np.random.default_rng(4),
                               [(5, False), (2, True), (3, False)])
    with torch.no_grad():
        logits, values = a3c._forward(rollouts)
        for b, r in enumerate(rollouts):
            alone_logits, alone_values = a3c.recompute(r)
            torch.testing.assert_close(logits[:len(r.actions), b], alone_logits)
            torch.testing.assert_close(values[:len(r.states), b], alone_values)
        batched = a3c.losses(rollouts)
        alone = [a3c.losses([r]) for r in rollouts]
    for term in ("loss", "policy_loss", "value_loss", "entropy"):
        torch.testing.assert_close(batched[term], sum(x[term] for x in alone))


def test_the_trainer_applies_one_update_per_batch_of_fresh_rollouts():
    from common.config import Config
    from learner.algos.a3c.trainer import A3CTrainer
    from learner.algos.base import Progress

    cfg = Config()
    cfg.a3c = A3CConfig(lstm_size=32, batch_rollouts=3)
    trainer = A3CTrainer(cfg, NET, learner_spec(), resolve(cfg.run.device))
    rng = np.random.default_rng(5)
    z = np.zeros((1, 32), np.float32)
    at = Progress(observations=0, frames=0, version=0)
    for i in range(7):
        frames = rng.integers(0, 255, (6 + 6 * 5, 60, 80), dtype=np.uint8)
        fed = Fed(lambda c: trainer.ingest(c, at), learner_spec(), RECURRENT)
        assert fed.add(chunk(f"a{i}", 1, 0, True, frames, [0] * 5, [-1.0] * 5, z, z)) == 5
        trainer.train(at)
    assert trainer.updates == 2 and len(trainer.pending) == 1


def test_rollouts_before_learning_starts_are_counted_and_dropped():
    from common.config import Config
    from learner.algos.a3c.trainer import A3CTrainer
    from learner.algos.base import Progress

    cfg = Config()
    cfg.a3c = A3CConfig(lstm_size=32, batch_rollouts=2, learning_starts=10)
    trainer = A3CTrainer(cfg, NET, learner_spec(), resolve(cfg.run.device))
    rng = np.random.default_rng(5)
    z = np.zeros((1, 32), np.float32)
    for i, seen in enumerate([0, 5, 10, 15]):  # observations the run had counted before each rollout
        frames = rng.integers(0, 255, (6 + 6 * 5, 60, 80), dtype=np.uint8)
        at = Progress(observations=seen, frames=seen, version=0)
        fed = Fed(lambda c: trainer.ingest(c, at), learner_spec(), RECURRENT)
        assert fed.add(chunk(f"a{i}", 1, 0, True, frames, [0] * 5, [-1.0] * 5, z, z)) == 5
        trainer.train(at)
    assert trainer.metrics()["experience/rollouts_before_learning"] == 2
    assert trainer.updates == 1 and not trainer.pending  # the two from 10 on made one batch


@pytest.mark.parametrize("correction", ["none", "vtrace"])
def test_the_one_pass_update_is_the_step_by_step_update_but_for_the_last_bits(correction):
    rollouts = random_rollouts(Fed(RolloutAssembler(learner_spec()), learner_spec(), RECURRENT), np.random.default_rng(6),
                               [(5, False), (2, True), (5, False)])
    torch.manual_seed(0)
    exact = A3C(A3CConfig(lstm_size=32, correction=correction, exact_recompute=True), NET, budget=100)
    torch.manual_seed(0)
    fast = A3C(A3CConfig(lstm_size=32, correction=correction), NET, budget=100)
    with torch.no_grad():
        a, b = exact.losses(rollouts), fast.losses(rollouts)
    for term in ("loss", "policy_loss", "value_loss", "entropy"):
        torch.testing.assert_close(a[term], b[term], rtol=1e-4, atol=1e-5)
    exact.update(rollouts, 0)
    fast.update(rollouts, 0)
    for (k, p), q in zip(exact.model.state_dict().items(), fast.model.state_dict().values()):
        torch.testing.assert_close(p, q, rtol=1e-4, atol=1e-6, msg=k)


def one_rollout_targets(cfg, r, logits, values):
    """(value targets, policy-gradient advantages or None) of one rollout by the one-rollout
    functions, the reference the learner's batched sweep is held to: logits (T, A), values
    (T + 1 or T,)."""
    from learner.algos.a3c.losses import n_step_returns
    from learner.algos.a3c.vtrace import vtrace

    t_len = len(r.actions)
    bootstrap = torch.zeros(()) if r.terminal else values[t_len]
    rewards = torch.from_numpy(r.rewards)
    if cfg.correction != "vtrace":
        return n_step_returns(rewards, bootstrap, r.terminal, cfg.gamma), None
    target_logp = torch.log_softmax(logits, -1).gather(1, torch.from_numpy(r.actions)[:, None]).squeeze(1)
    vt = vtrace(torch.from_numpy(r.behaviour_logp), target_logp, rewards, values[:t_len], bootstrap, r.terminal,
                cfg.gamma, cfg.vtrace_rho_bar, cfg.vtrace_c_bar)
    return vt["vs"], vt["advantages"]


@pytest.mark.parametrize("correction", ["none", "vtrace"])
def test_the_batched_update_takes_each_rollouts_own_targets(correction):
    """The update's loss over a batch (one sweep for all rollouts' targets) is a3c_loss over
    the targets each rollout gets alone from n_step_returns or vtrace."""
    from learner.algos.a3c.losses import a3c_loss

    a3c = A3C(A3CConfig(lstm_size=32, correction=correction), NET, budget=100)
    rollouts = random_rollouts(Fed(RolloutAssembler(learner_spec()), learner_spec(), RECURRENT), np.random.default_rng(8),
                               [(5, False), (1, True), (4, True), (5, False)])
    with torch.no_grad():
        logits, values = a3c._forward(rollouts)
        parts = [one_rollout_targets(a3c.cfg, r, logits[:len(r.actions), b], values[:len(r.states), b])
                 for b, r in enumerate(rollouts)]
        returns = torch.cat([p[0] for p in parts])
        pg = None if correction == "none" else torch.cat([p[1] for p in parts])
        want = a3c_loss(torch.cat([logits[:len(r.actions), b] for b, r in enumerate(rollouts)]),
                        torch.cat([values[:len(r.actions), b] for b, r in enumerate(rollouts)]),
                        torch.cat([torch.from_numpy(r.actions) for r in rollouts]), returns,
                        a3c.cfg.entropy_beta, a3c.cfg.value_coef, pg)
        got = a3c.losses(rollouts)
    for term in ("loss", "policy_loss", "value_loss", "entropy"):
        torch.testing.assert_close(got[term], want[term], rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("correction", ["none", "vtrace"])
def test_normalized_advantages_weigh_the_policy_gradient_at_mean_0_and_deviation_1(correction):
    from learner.algos.a3c.losses import a3c_loss

    rollouts = random_rollouts(Fed(RolloutAssembler(learner_spec()), learner_spec(), RECURRENT), np.random.default_rng(7),
                               [(5, False), (3, True)])
    torch.manual_seed(0)
    plain = A3C(A3CConfig(lstm_size=32, correction=correction), NET, budget=100)
    torch.manual_seed(0)
    norm = A3C(A3CConfig(lstm_size=32, correction=correction, normalize_advantages=True), NET, budget=100)
    with torch.no_grad():
        logits, values = plain._forward(rollouts)
        parts = [one_rollout_targets(plain.cfg, r, logits[:len(r.actions), b], values[:len(r.states), b])
                 for b, r in enumerate(rollouts)]
        lg = torch.cat([logits[:len(r.actions), b] for b, r in enumerate(rollouts)])
        v = torch.cat([values[:len(r.actions), b] for b, r in enumerate(rollouts)])
        returns = torch.cat([p[0] for p in parts])
        adv = returns - v if correction == "none" else torch.cat([p[1] for p in parts])
        want = a3c_loss(lg, v, torch.cat([torch.from_numpy(r.actions) for r in rollouts]), returns,
                        pg_advantages=(adv - adv.mean()) / (adv.std() + 1e-8))
        got, before = norm.losses(rollouts), plain.losses(rollouts)
    torch.testing.assert_close(got["policy_loss"], want["policy_loss"])
    torch.testing.assert_close(got["value_loss"], before["value_loss"])  # the critic is untouched
    assert not torch.allclose(got["policy_loss"], before["policy_loss"])


def test_input_statistics_see_each_rollouts_frames_and_not_the_padding():
    """--a3c.normalize_input: a batch of rollouts of different lengths is padded to the longest
    for its forward pass; the statistics count the rollouts' states alone."""
    a3c = A3C(A3CConfig(lstm_size=32, normalize_input=True), NET, budget=100)
    rollouts = random_rollouts(Fed(RolloutAssembler(learner_spec()), learner_spec(), RECURRENT), np.random.default_rng(5),
                               [(5, False), (2, True), (3, False)])
    a3c.update(rollouts, 0)
    states = np.concatenate([r.states for r in rollouts]).astype(np.float64) / 255.0
    norm = a3c.model.trunk.norm
    assert float(norm.count) == len(states) == 6 + 2 + 4  # T + 1 states, T after a terminal
    np.testing.assert_allclose(norm.mean.numpy(), states.mean(0), atol=1e-5)
    np.testing.assert_allclose(norm.var.numpy(), states.var(0), atol=1e-5)


def test_passes_take_that_many_steps_over_one_batch_and_the_clip_reports_what_it_held_back():
    """--a3c.passes 3 --a3c.clip 0.1: three optimizer steps from one batch, each recomputing the
    policy, which moves away from the actors' until the clip holds part of the batch back."""
    rng = np.random.default_rng(6)
    rollouts = random_rollouts(Fed(RolloutAssembler(learner_spec()), learner_spec(), RECURRENT), rng,
                               [(5, False), (4, True)])
    torch.manual_seed(0)
    a3c = A3C(A3CConfig(lstm_size=32, lr=3e-2, optimizer="adam", clip=0.1, passes=3, correction="vtrace"), NET,
              budget=10**9)
    with torch.no_grad():
        before = [a3c.recompute(r)[0].clone() for r in rollouts]
    out = a3c.update(rollouts, 0)
    assert a3c.updates == 3
    assert 0.0 < out["losses/clip_fraction"] <= 1.0  # a learning rate this large moves past the clip by the third pass
    with torch.no_grad():
        assert any(not torch.allclose(a3c.recompute(r)[0], b) for r, b in zip(rollouts, before))
    one = A3C(A3CConfig(lstm_size=32), NET, budget=100)
    assert "losses/clip_fraction" not in one.update(rollouts, 0) and one.updates == 1
