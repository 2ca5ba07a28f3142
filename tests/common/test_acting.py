"""The one acting step that actors, evaluation and the policy service share, its rule picked by
the network's head (each algorithm's folder registers its own): a batch answers as each of its
stacks would alone, epsilon-greedy explores at its rate, a sampling rule carries its recurrent
state and reports the log-probabilities of the actions it chose, the uniform rule needs no
network."""
import numpy as np
import pytest
import torch

from common.acting import UniformActing, acting_for, rule_of
from learner.algos.a3c.acting import LSTMActing
from learner.algos.dqn.acting import QActing

Q = {"arch": "mnih2013", "head": "q", "history": 6, "height": 60, "width": 80, "n_actions": 3}
LSTM = dict(Q, head="lstm_actor_critic", lstm_size=16)


def stacks(n, seed=0):
    return np.random.default_rng(seed).integers(0, 255, (n, 6, 60, 80), dtype=np.uint8)


def test_the_head_picks_the_rule():
    torch.manual_seed(0)
    assert isinstance(acting_for(Q, 0), QActing) and isinstance(acting_for(LSTM, 0), LSTMActing)
    dueling = acting_for(dict(Q, head="dueling"), 0)
    assert isinstance(dueling, QActing) and dueling.step(stacks(2)).outputs["q"].shape == (2, 3)
    assert rule_of(dict(Q, head="uniform")) is UniformActing
    with pytest.raises(ValueError, match="unknown head"):
        rule_of(dict(Q, head="ppo"))
    with pytest.raises(ValueError, match="unknown head"):
        rule_of({})


def test_the_uniform_rule_draws_what_epsilon_greedy_draws_at_epsilon_one_with_no_network():
    """The random baseline and an evaluator without weights: the stream of a Q head's rule at
    epsilon 1 (one integer per stack and step), and nothing to compute."""
    uniform, q = acting_for(dict(Q, head="uniform"), 5), acting_for(Q, 5)
    assert not list(uniform.model.parameters())
    x = stacks(3)
    for _ in range(20):
        assert uniform.step(x).actions.tolist() == q.step(x, epsilon=1.0, outputs=False).actions.tolist()
    s = uniform.step(x, logp=True)
    assert np.allclose(s.logp, -np.log(3)) and s.state is None and not s.outputs


def test_each_rule_declares_the_arrays_it_can_fill_and_its_evaluation_epsilon():
    from common.config import Config

    cfg = Config.from_dict({"dqn": {"eval_epsilon": 0.2}})
    assert set(QActing.gives) == {"behaviour_logp", "priorities"} and QActing.sends == ()
    assert LSTMActing.sends == ("behaviour_logp", "lstm_h", "lstm_c") and set(LSTMActing.sends) <= set(LSTMActing.gives)
    assert QActing.eval_epsilon(cfg) == 0.2 and LSTMActing.eval_epsilon(cfg) == 0.0 == UniformActing.eval_epsilon(cfg)


def test_greedy_q_actions_of_a_batch_are_each_stack_s_own():
    torch.manual_seed(0)
    act = acting_for(Q, 0)
    x = stacks(5)
    batch = act.step(x, epsilon=0.0)
    for i in range(5):
        alone = act.step(x[i:i + 1], epsilon=0.0)
        assert alone.actions[0] == batch.actions[i]
        np.testing.assert_allclose(alone.outputs["q"][0], batch.outputs["q"][i], rtol=1e-5, atol=1e-6)
    assert batch.logp is None and batch.state is None


def test_epsilon_explores_at_its_rate_without_a_forward_pass_when_nothing_is_wanted():
    torch.manual_seed(0)
    act = acting_for(Q, 0)
    x = stacks(1)
    calls = []
    act.model.register_forward_hook(lambda *a: calls.append(1))
    seen = {int(act.step(x, epsilon=1.0, outputs=False).actions[0]) for _ in range(60)}
    assert seen == {0, 1, 2} and not calls
    greedy = int(act.step(x, epsilon=0.0).actions[0])
    share = np.mean([act.step(x, epsilon=0.5, outputs=False).actions[0] == greedy for _ in range(600)])
    assert share == pytest.approx(0.5 + 0.5 / 3, abs=0.07)


def test_sampling_carries_the_state_and_reports_the_chosen_actions_log_probabilities():
    torch.manual_seed(0)
    act = acting_for(LSTM, 0)
    x = stacks(4)
    s1 = act.step(x)
    s2 = act.step(x, state=s1.state)
    assert not torch.equal(s1.state[0], s2.state[0])
    with torch.no_grad():
        logits, _, _ = act.model(torch.from_numpy(x)[None], act.initial_state(4))
    expect = torch.log_softmax(logits[0], -1).gather(1, torch.from_numpy(s1.actions)[:, None])[:, 0]
    assert s1.logp.tolist() == expect.numpy().tolist()
    np.testing.assert_allclose(s1.outputs["probs"].sum(1), 1.0, rtol=1e-5)
    greedy = act.step(x, greedy=np.ones(4, bool))
    assert greedy.actions.tolist() == greedy.outputs["probs"].argmax(1).tolist()
