"""The LSTM-A3C network: shapes, episode-start resets, and exact recomputation of a rollout."""
import torch

from common.networks import build_network
from learner.algos.a3c.networks import RecurrentActorCritic

NET = {"arch": "mnih2013", "head": "lstm_actor_critic", "history": 6, "height": 60, "width": 80, "n_actions": 7, "lstm_size": 32}


def net():
    torch.manual_seed(0)
    return build_network(NET).eval()


def frames(t, b, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 255, (t, b, 6, 60, 80), dtype=torch.uint8, generator=g)


def test_shapes_and_shared_trunk():
    m = net()
    assert isinstance(m, RecurrentActorCritic)
    logits, values, (h, c) = m(frames(5, 2), m.initial_state(2))
    assert logits.shape == (5, 2, 7) and values.shape == (5, 2) and h.shape == c.shape == (2, 32)


def test_recomputing_a_rollout_from_its_initial_state_gives_the_actors_probabilities():
    m = net()
    x = frames(5, 1, seed=1)
    with torch.no_grad():
        # the actor: one step at a time, carrying the state; the rollout starts mid-episode
        state = (torch.randn(1, 32), torch.randn(1, 32))
        initial = (state[0].clone(), state[1].clone())
        acted = []
        for t in range(5):
            logits, _, state = m(x[t:t + 1], state)
            acted.append(torch.softmax(logits[0, 0], -1))
        # the learner: the whole rollout in one call from the stored initial state
        logits, _, final = m(x, initial)
    assert torch.equal(torch.softmax(logits[:, 0], -1), torch.stack(acted))
    assert torch.equal(final[0], state[0]) and torch.equal(final[1], state[1])


def test_state_is_reset_at_an_episode_start():
    m = net()
    x = frames(3, 1, seed=2)
    starts = torch.tensor([[False], [True], [False]])
    with torch.no_grad():
        noisy = (torch.randn(1, 32), torch.randn(1, 32))
        logits, _, _ = m(x, noisy, starts)
        fresh, _, _ = m(x[1:], m.initial_state(1))
    assert torch.equal(logits[1:], fresh)  # nothing of the old episode's state leaks past the start


def test_rollouts_batched_side_by_side_agree_with_one_at_a_time():
    m = net()
    x = frames(5, 3, seed=4)
    with torch.no_grad():
        together, _, _ = m(x, m.initial_state(3))
        alone = torch.cat([m(x[:, i:i + 1], m.initial_state(1))[0] for i in range(3)], dim=1)
    assert torch.allclose(together, alone, atol=1e-5)


def test_sequences_of_different_lengths_give_each_ones_step_by_step_numbers_but_for_the_last_bits():
    """The learner's fast path: the trunk over the real frames of all sequences in one call,
    the LSTM over them padded to the longest in one call; each from its own state."""
    m = net()
    lengths = [6, 2, 4]
    x = [frames(t, 1, seed=10 + t) for t in lengths]
    state = (torch.randn(3, 32), torch.randn(3, 32))
    with torch.no_grad():
        logits, values = m.sequences(torch.cat([f[:, 0] for f in x]), lengths, state)
        for b, t in enumerate(lengths):
            alone = m(x[b], (state[0][b:b + 1], state[1][b:b + 1]))
            torch.testing.assert_close(logits[:t, b], alone[0][:, 0], rtol=1e-4, atol=1e-5)
            torch.testing.assert_close(values[:t, b], alone[1][:, 0], rtol=1e-4, atol=1e-5)
    assert logits.shape == (6, 3, m.policy.out_features) and values.shape == (6, 3)

