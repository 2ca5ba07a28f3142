"""DQN loss, targets, clipping, schedules against values computed by hand."""
import numpy as np
import pytest
import torch

from common.config import Config
from common.devices import resolve
from feeding import Fed
from learner.algos.dqn.losses import dqn_loss, td_targets
from learner.algos.dqn.trainer import DQN
from learner.algos.optim import clip_gradients

NET = {"arch": "mnih2013", "history": 6, "height": 60, "width": 80, "n_actions": 3}


def test_td_targets_bootstrap_except_at_terminals():
    next_q = torch.tensor([[1.0, 3.0, 2.0], [0.5, -1.0, 0.0], [4.0, 4.0, 5.0]])
    rewards = torch.tensor([1.0, -1.0, 0.0])
    terminals = torch.tensor([False, True, False])
    got = td_targets(next_q, rewards, terminals, gamma=0.9)
    # by hand: 1 + 0.9*3 ; -1 (terminal) ; 0 + 0.9*5
    assert torch.allclose(got, torch.tensor([3.7, -1.0, 4.5]))


def test_mse_loss_is_half_the_mean_squared_td_error_of_the_chosen_actions():
    q = torch.tensor([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    actions = torch.tensor([2, 0])
    targets = torch.tensor([2.0, 7.0])
    # chosen 3 and 4: errors 1 and -3 -> 0.5 * (1 + 9) / 2
    assert float(dqn_loss(q, actions, targets, "mse")) == pytest.approx(2.5)
    # huber: 0.5*1^2 and 3-0.5 -> mean 1.5
    assert float(dqn_loss(q, actions, targets, "huber")) == pytest.approx(1.5)


def hand_batch():
    """Four transitions, one of them terminal, to compute an update by hand."""
    rng = np.random.default_rng(0)
    return {"states": rng.integers(0, 255, (4, 6, 60, 80), dtype=np.uint8),
            "next_states": rng.integers(0, 255, (4, 6, 60, 80), dtype=np.uint8),
            "actions": np.array([0, 1, 2, 1]), "rewards": np.array([1, 0, -1, 1], np.float32),
            "terminals": np.array([False, False, True, False])}


def test_dqn_update_matches_a_hand_computed_target_and_gradient_step():
    cfg = Config()
    cfg.dqn.gamma, cfg.dqn.grad_clip = 0.5, 0.0
    dqn = DQN(cfg, NET)
    batch = hand_batch()
    with torch.no_grad():
        nq = dqn.target(torch.from_numpy(batch["next_states"])).numpy()
        q = dqn.online(torch.from_numpy(batch["states"])).numpy()
    target = batch["rewards"] + 0.5 * (1 - batch["terminals"]) * nq.max(1)
    want_loss = 0.5 * np.mean((q[np.arange(4), batch["actions"]] - target) ** 2)
    out = dqn.update(batch, observations=0)
    assert out["losses/td_loss"] == pytest.approx(want_loss, rel=1e-4)
    assert dqn.updates == 1


def test_gradient_elements_are_clipped_to_ten():
    p = torch.nn.Parameter(torch.zeros(4))
    p.grad = torch.tensor([-50.0, -3.0, 9.99, 1e6])
    clip_gradients([p], 10.0)
    assert p.grad.tolist() == pytest.approx([-10.0, -3.0, 9.99, 10.0])


def test_learning_rate_decays_linearly_over_the_budget():
    cfg = Config()
    cfg.run.total_observations = 1000
    dqn = DQN(cfg, NET)
    assert dqn.learning_rate(0) == pytest.approx(2e-5)
    assert dqn.learning_rate(500) == pytest.approx(1e-5)
    assert dqn.learning_rate(1000) == pytest.approx(0.0)


def test_epsilon_is_one_before_learning_then_anneals_over_frames():
    dqn = DQN(Config(), NET)
    assert dqn.epsilon(None) == 1.0
    assert dqn.epsilon(1_000_000) == pytest.approx(0.55)
    assert dqn.epsilon(5_000_000) == pytest.approx(0.1)


def test_target_network_syncs_every_period():
    cfg = Config()
    cfg.dqn.target_update_period = 2
    dqn = DQN(cfg, NET)
    rng = np.random.default_rng(1)
    batch = {"states": rng.integers(0, 255, (8, 6, 60, 80), dtype=np.uint8),
             "next_states": rng.integers(0, 255, (8, 6, 60, 80), dtype=np.uint8),
             "actions": np.zeros(8, np.int64), "rewards": np.ones(8, np.float32), "terminals": np.zeros(8, bool)}
    cfg.dqn.lr = 1e-2
    dqn.d.lr = 1e-2
    dqn.update(batch, 0)
    same = all(torch.equal(a, b) for a, b in zip(dqn.online.state_dict().values(), dqn.target.state_dict().values()))
    assert not same
    dqn.update(batch, 0)
    same = all(torch.equal(a, b) for a, b in zip(dqn.online.state_dict().values(), dqn.target.state_dict().values()))
    assert same


def test_double_dqn_targets_let_the_online_network_pick_and_the_target_network_value():
    from learner.algos.dqn.losses import double_td_targets

    online = torch.tensor([[1.0, 3.0, 2.0], [0.5, -1.0, 0.0], [9.0, 0.0, 1.0]])
    target = torch.tensor([[5.0, 1.0, 4.0], [2.0, 2.0, 2.0], [0.0, 7.0, 8.0]])
    rewards = torch.tensor([1.0, -1.0, 0.0])
    terminals = torch.tensor([False, True, False])
    got = double_td_targets(online, target, rewards, terminals, gamma=0.9)
    # the online picks 1, -, 0; the target values them 1, -, 0: 1 + 0.9*1 ; -1 ; 0 + 0.9*0
    assert torch.allclose(got, torch.tensor([1.9, -1.0, 0.0]))
    assert torch.allclose(td_targets(target, rewards, terminals, 0.9), torch.tensor([5.5, -1.0, 7.2]))  # plain: max


def test_a_double_dqn_update_uses_its_targets():
    cfg = Config()
    cfg.dqn.gamma, cfg.dqn.grad_clip, cfg.dqn.double = 0.5, 0.0, True
    dqn = DQN(cfg, NET)
    batch = hand_batch()
    with torch.no_grad():
        dqn.target.head.bias.add_(torch.tensor([0.0, 1.0, -1.0]))  # the two networks now disagree
        nq_t = dqn.target(torch.from_numpy(batch["next_states"])).numpy()
        nq_o = dqn.online(torch.from_numpy(batch["next_states"])).numpy()
        q = dqn.online(torch.from_numpy(batch["states"])).numpy()
    target = batch["rewards"] + 0.5 * (1 - batch["terminals"]) * nq_t[np.arange(4), nq_o.argmax(1)]
    want_loss = 0.5 * np.mean((q[np.arange(4), batch["actions"]] - target) ** 2)
    assert dqn.update(batch, observations=0)["losses/td_loss"] == pytest.approx(want_loss, rel=1e-4)


def test_the_dueling_head_is_a_value_plus_centred_advantages():
    from common.networks import build_network
    from learner.algos.dqn.networks import DuelingQNetwork

    cfg = Config()
    cfg.dqn.dueling = True
    dqn = DQN(cfg, NET)
    assert isinstance(dqn.online, DuelingQNetwork) and isinstance(dqn.target, DuelingQNetwork)
    x = torch.from_numpy(np.random.default_rng(1).integers(0, 255, (3, 6, 60, 80), dtype=np.uint8))
    with torch.no_grad():
        feats = dqn.online.trunk(x)
        v, a = dqn.online.value(feats), dqn.online.advantage(feats)
        q = dqn.online(x)
    assert torch.allclose(q, v + a - a.mean(1, keepdim=True), atol=1e-6)
    assert torch.allclose(q.mean(1, keepdim=True), v, atol=1e-5)  # the advantages are centred
    assert isinstance(build_network(dict(NET, head="dueling")), DuelingQNetwork)


def test_adam_is_an_option_and_resumes_with_its_moments():
    cfg = Config()
    cfg.dqn.optimizer, cfg.dqn.lr = "adam", 1e-3
    dqn = DQN(cfg, NET)
    assert isinstance(dqn.optimizer, torch.optim.Adam) and dqn.optimizer.defaults["eps"] == pytest.approx(1.5e-4)
    rng = np.random.default_rng(2)
    batch = {"states": rng.integers(0, 255, (8, 6, 60, 80), dtype=np.uint8),
             "next_states": rng.integers(0, 255, (8, 6, 60, 80), dtype=np.uint8),
             "actions": rng.integers(0, 3, 8), "rewards": np.ones(8, np.float32), "terminals": np.zeros(8, bool)}
    before = {k: v.clone() for k, v in dqn.online.state_dict().items()}
    dqn.update(batch, 0)
    assert any(not torch.equal(before[k], v) for k, v in dqn.online.state_dict().items())
    again = DQN(cfg, NET)
    again.load_state_dict(dqn.state_dict())
    assert again.optimizer.state_dict()["state"][0]["exp_avg"].equal(dqn.optimizer.state_dict()["state"][0]["exp_avg"])


def test_an_n_step_batch_bootstraps_with_each_transitions_own_discount():
    cfg = Config()
    cfg.dqn.gamma, cfg.dqn.grad_clip, cfg.dqn.n_step = 0.5, 0.0, 3
    dqn = DQN(cfg, NET)
    batch = dict(hand_batch(), discounts=np.array([0.125, 0.25, 0.5, 0.125], np.float32))
    with torch.no_grad():
        nq = dqn.target(torch.from_numpy(batch["next_states"])).numpy()
        q = dqn.online(torch.from_numpy(batch["states"])).numpy()
    target = batch["rewards"] + batch["discounts"] * (1 - batch["terminals"]) * nq.max(1)
    want_loss = 0.5 * np.mean((q[np.arange(4), batch["actions"]] - target) ** 2)
    assert dqn.update(batch, observations=0)["losses/td_loss"] == pytest.approx(want_loss, rel=1e-4)


def test_the_trainer_trains_on_n_step_returns_when_asked():
    from learner.algos.dqn.trainer import DQNTrainer
    from learner.algos.base import Progress
    from protos import decode, encode
    from protos.experience import ObsSpec

    frames = np.random.default_rng(3).integers(0, 255, (8, 60, 80), dtype=np.uint8)
    meta = {"actor_id": "a", "episode_id": 1, "seq": 0, "first": True, "terminal": False, "truncated": False,
            "n_steps": 6, "policy_version": 0, "chunk": 0}
    rewards = np.array([0, 0, 0, 0, 0, 1], np.float32)
    msg = decode(encode("experience", meta, {"frames": frames, "actions": np.zeros(6, np.int32),
                                             "rewards": rewards, "raw_rewards": rewards}))
    losses = {}
    for n in (1, 3):
        cfg = Config()
        cfg.dqn.n_step, cfg.dqn.learning_starts, cfg.dqn.replay_ratio, cfg.dqn.batch_size = n, 1, 0.0, 16
        trainer = DQNTrainer(cfg, {**NET, "history": 2}, ObsSpec(60, 80, 2, 1, 3), resolve(cfg.run.device))
        Fed(lambda c: trainer.ingest(c, Progress(0, 0, 0)), ObsSpec(60, 80, 2, 1, 3)).add(msg)
        assert trainer.train(Progress(6, 6, 0))
        losses[n] = trainer.metrics()["losses/td_loss"]
    # same weights, same draws: only the targets differ (three steps reach the reward from step 3 on)
    assert losses[1] != pytest.approx(losses[3], rel=1e-3)


def test_input_statistics_follow_the_batches_trained_on_and_reach_the_target():
    """--dqn.normalize_input: each update folds its batch's states (not the next states) into
    the online network's statistics, and a target sync copies them with the weights."""
    cfg = Config()
    cfg.dqn.normalize_input, cfg.dqn.target_update_period = True, 2
    dqn = DQN(cfg, NET)
    rng = np.random.default_rng(3)
    batch = {"states": rng.integers(0, 255, (8, 6, 60, 80), dtype=np.uint8),
             "next_states": rng.integers(0, 255, (8, 6, 60, 80), dtype=np.uint8),
             "actions": np.zeros(8, np.int64), "rewards": np.ones(8, np.float32), "terminals": np.zeros(8, bool)}
    dqn.update(batch, 0)
    online, target = dqn.online.trunk.norm, dqn.target.trunk.norm
    assert float(online.count) == 8 and float(target.count) == 0
    np.testing.assert_allclose(online.mean.numpy(), batch["states"].mean(0) / 255.0, atol=1e-5)
    dqn.update(batch, 0)  # the sync
    assert float(online.count) == float(target.count) == 16
    assert torch.equal(online.mean, target.mean) and torch.equal(online.var, target.var)
