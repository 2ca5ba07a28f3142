"""Actor policies: epsilon-greedy DQN, and the sampling LSTM policy of A3C."""
import numpy as np
import torch

from actor.policy import Policy
from common.networks import to_arrays

NET = {"arch": "mnih2013", "history": 6, "height": 60, "width": 80, "n_actions": 3}


def stacks(n, seed=0):
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 255, (6, 60, 80), dtype=np.uint8) for _ in range(n)]


def test_lstm_state_lives_for_one_episode_only():
    p = Policy(dict(NET, head="lstm_actor_critic", lstm_size=16), seed=0)
    for s in stacks(3):
        p.act(s)
    h, _ = p.state_arrays()
    assert np.abs(h).sum() > 0  # it carried information through the episode
    p.begin_episode()
    h, c = p.state_arrays()
    assert not h.any() and not c.any() and h.shape == (1, 16)


def test_same_episode_replayed_from_its_start_gives_the_same_log_probabilities():
    p = Policy(dict(NET, head="lstm_actor_critic", lstm_size=16), seed=0)
    q = Policy(dict(NET, head="lstm_actor_critic", lstm_size=16), seed=0)
    q.load(1, to_arrays(p.model))
    for policy in (p, q):
        policy.begin_episode()
    for s in stacks(4, seed=1):
        assert p.act(s) == q.act(s)  # same weights, same state, same generator: same action and logp


def test_sampled_actions_follow_the_policy_and_log_probs_are_consistent():
    p = Policy(dict(NET, head="lstm_actor_critic", lstm_size=16), seed=3)
    s = stacks(1)[0]
    for _ in range(5):
        p.begin_episode()
        a, lp = p.act(s)
        with torch.no_grad():
            logits, _, _ = p.model(torch.from_numpy(s)[None, None], p.model.initial_state(1))
        assert lp == float(torch.log_softmax(logits[0, 0], -1)[a])


def test_epsilon_greedy_is_greedy_at_zero_and_uniform_before_weights():
    g = Policy(dict(NET, head="q"), seed=0)
    assert not g.recurrent and g.state_arrays() is None
    s = stacks(1)[0]
    before = {g.act(s)[0] for _ in range(60)}
    assert before == {0, 1, 2}  # no weights yet: random
    g.load(1, to_arrays(g.model))
    g.epsilon = 0.0
    with torch.no_grad():
        best = int(g.model(torch.from_numpy(s)[None]).argmax())
    assert {g.act(s)[0] for _ in range(10)} == {best}
