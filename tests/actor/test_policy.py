"""Actor policies: epsilon-greedy DQN, the sampling LSTM policy of A3C, and the arrays their
acting rules fill for a chunk."""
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


def test_the_arrays_a_chunk_carries_are_the_ones_the_acting_rule_can_fill():
    """What the welcome lists (settings.arrays), checked against the head's acting rule (its
    `gives`), and what it makes the rule compute; a welcome listing none: what the rule sends."""
    base = ("frames", "actions", "rewards", "raw_rewards")
    q, lstm = Policy(dict(NET, head="q"), seed=0), Policy(dict(NET, head="lstm_actor_critic", lstm_size=16), seed=0)
    assert q.chunk_arrays(None) == base and not (q.wants_logp or q.wants_q)
    assert lstm.chunk_arrays(None) == base + ("behaviour_logp", "lstm_h", "lstm_c") and lstm.wants_logp
    assert q.chunk_arrays(base + ("priorities",)) == base + ("priorities",) and q.wants_q and not q.wants_logp
    assert q.chunk_arrays(base + ("behaviour_logp",)) and q.wants_logp and not q.wants_q
    for policy, asked in ((q, "lstm_h"), (lstm, "priorities")):
        try:
            policy.chunk_arrays(base + (asked,))
        except ValueError as e:
            assert asked in str(e) and policy.net_desc["head"] in str(e)
        else:
            raise AssertionError(f"{policy.net_desc['head']} cannot give {asked}")
    s = stacks(1)[0]
    q.load(1, to_arrays(q.model))
    q.epsilon = 0.0
    q.chunk_arrays(base + ("behaviour_logp", "priorities"))
    action, logp = q.act(s)
    assert logp == 0.0 and q.last_q.shape == (1, 3) and int(q.last_q[0].argmax()) == action  # greedy: probability 1
