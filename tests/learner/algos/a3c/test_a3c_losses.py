"""A3C n-step returns and loss, and V-trace, against values computed by hand / in numpy."""
import numpy as np
import pytest
import torch

from learner.algos.a3c.losses import a3c_loss, n_step_returns
from learner.algos.a3c.vtrace import vtrace


def test_n_step_returns_bootstrap_unless_terminal():
    r = torch.tensor([1.0, 0.0, -1.0])
    v = torch.tensor(2.0)
    # by hand, gamma 0.5: R2 = -1 + 0.5*2 = 0 ; R1 = 0 + 0.5*0 = 0 ; R0 = 1 + 0 = 1
    assert n_step_returns(r, v, terminal=False, gamma=0.5).tolist() == [1.0, 0.0, 0.0]
    # terminal: R2 = -1 ; R1 = -0.5 ; R0 = 0.75
    assert n_step_returns(r, v, terminal=True, gamma=0.5).tolist() == [0.75, -0.5, -1.0]


def test_a3c_loss_terms_by_hand():
    logits = torch.tensor([[0.0, 0.0], [1.0, 0.0]], requires_grad=True)
    values = torch.tensor([0.5, 1.0], requires_grad=True)
    actions = torch.tensor([1, 0])
    returns = torch.tensor([1.5, 0.0])
    out = a3c_loss(logits, values, actions, returns, entropy_beta=0.01, value_coef=0.5)
    f = {k: float(x.detach()) for k, x in out.items()}
    lp0 = np.log(0.5)
    p1 = np.exp(1) / (np.exp(1) + 1)
    lp1 = np.log(p1)
    adv = np.array([1.0, -1.0])
    assert f["policy_loss"] == pytest.approx(-(lp0 * adv[0] + lp1 * adv[1]), rel=1e-6)
    assert f["value_loss"] == pytest.approx(0.5 * (1 + 1))
    h = -(2 * 0.5 * lp0) - (p1 * lp1 + (1 - p1) * np.log(1 - p1))
    assert f["entropy"] == pytest.approx(h, rel=1e-6)
    assert f["loss"] == pytest.approx(f["policy_loss"] + 0.5 * 1.0 - 0.01 * h, rel=1e-6)
    out["loss"].backward()
    # the critic's gradient is value_coef * (V - R): 0.5 * [-1, 1]; the baseline gets no policy gradient
    assert values.grad.tolist() == pytest.approx([-0.5, 0.5])


def vtrace_numpy(mu, pi, r, v, boot, terminal, gamma, rho_bar=1.0, c_bar=1.0):
    """The definition, written directly as nested sums (IMPALA eq. 1)."""
    T = len(r)
    ratio = np.exp(pi - mu)
    rho, c = np.minimum(rho_bar, ratio), np.minimum(c_bar, ratio)
    disc = np.full(T, gamma)
    if terminal:
        disc[-1] = 0.0
    v_next = np.append(v[1:], boot)
    delta = rho * (r + disc * v_next - v)
    vs = np.zeros(T)
    for s in range(T):
        total, coef = 0.0, 1.0
        for t in range(s, T):
            total += coef * delta[t]
            coef *= disc[t] * c[t]
        vs[s] = v[s] + total
    vs_next = np.append(vs[1:], boot)
    return vs, rho * (r + disc * vs_next - v)


@pytest.mark.parametrize("terminal", [False, True])
@pytest.mark.parametrize("seed", range(5))
def test_vtrace_matches_a_direct_numpy_implementation(seed, terminal):
    rng = np.random.default_rng(seed)
    T = 5
    mu, pi = np.log(rng.uniform(0.05, 1, T)), np.log(rng.uniform(0.05, 1, T))
    r, v, boot = rng.normal(size=T), rng.normal(size=T), rng.normal()
    want_vs, want_adv = vtrace_numpy(mu, pi, r, v, boot, terminal, 0.9)
    t = lambda a: torch.tensor(a, dtype=torch.float64)  # noqa: E731
    got = vtrace(t(mu), t(pi), t(r), t(v), t(boot), terminal, 0.9)
    assert got["vs"].numpy() == pytest.approx(want_vs)
    assert got["advantages"].numpy() == pytest.approx(want_adv)


def test_vtrace_on_policy_equals_n_step_returns():
    rng = np.random.default_rng(3)
    lp = torch.tensor(np.log(rng.uniform(0.1, 1, 4)))
    r, v, boot = torch.tensor(rng.normal(size=4)), torch.tensor(rng.normal(size=4)), torch.tensor(0.7)
    got = vtrace(lp, lp, r, v, boot, terminal=False, gamma=0.95)
    assert torch.allclose(got["vs"], n_step_returns(r, boot, terminal=False, gamma=0.95))


def test_the_batched_sweeps_give_each_rollouts_own_returns_and_vtrace():
    """n_step_returns_batch and vtrace_batch over rollouts of lengths 1..6, some terminal,
    padded with garbage: each column's real steps are the one-rollout functions' numbers, bit
    for bit, and the padding reads 0."""
    from learner.algos.a3c.losses import n_step_returns_batch
    from learner.algos.a3c.vtrace import vtrace_batch

    rng = np.random.default_rng(3)
    lengths, terminal = [6, 1, 3, 6, 2], [False, True, True, False, False]
    T, B = max(lengths), len(lengths)
    garbage = lambda: torch.from_numpy(rng.normal(size=(T, B)).astype(np.float32)) * 100
    rewards, values, mu, pi = garbage(), garbage(), garbage() / 100, garbage() / 100
    boot = torch.from_numpy(rng.normal(size=B).astype(np.float32))
    for b, (n, term) in enumerate(zip(lengths, terminal)):
        rewards[n:, b] = values[n:, b] = mu[n:, b] = pi[n:, b] = float("nan") if b % 2 else 1e9
    boot_b = torch.where(torch.tensor(terminal), 0.0, boot)
    lens, terms = torch.tensor(lengths), torch.tensor(terminal)
    returns = n_step_returns_batch(rewards, boot_b, lens, 0.9)
    vt = vtrace_batch(mu, pi, rewards, values, boot_b, lens, terms, 0.9, 1.0, 0.8)
    for b, (n, term) in enumerate(zip(lengths, terminal)):
        want = n_step_returns(rewards[:n, b], boot[b], term, 0.9)
        assert torch.equal(returns[:n, b], want) and torch.equal(returns[n:, b], torch.zeros(T - n))
        one = vtrace(mu[:n, b], pi[:n, b], rewards[:n, b], values[:n, b], boot[b], term, 0.9, 1.0, 0.8)
        for key in ("vs", "advantages", "rhos"):
            assert torch.equal(vt[key][:n, b], one[key]), (b, key)
            assert torch.equal(vt[key][n:, b], torch.zeros(T - n)), (b, key)


def test_the_clipped_surrogate_by_hand_and_its_gradient_at_ratio_one_is_the_policy_gradients():
    """--a3c.clip: -min(r A, clip(r) A), r = pi / mu. At r = 1 (the learner's policy is the
    actor's) its gradient is the plain policy gradient's; past the clip, on the side the
    advantage pushes, the term is constant: no gradient pushes the ratio further."""
    logits = torch.tensor([[0.2, -0.1, 0.5], [1.0, 0.0, -1.0], [0.3, 0.3, 0.3]], requires_grad=True)
    actions = torch.tensor([2, 0, 1])
    values, returns = torch.zeros(3), torch.zeros(3)
    adv = torch.tensor([1.0, -2.0, 0.5])
    logp = torch.log_softmax(logits, -1).gather(1, actions[:, None]).squeeze(1).detach()

    def grad(**kw):
        logits.grad = None
        a3c_loss(logits, values, actions, returns, 0.0, 0.0, adv, **kw)["policy_loss"].backward()
        return logits.grad.clone()

    torch.testing.assert_close(grad(clip=0.2, behaviour_logp=logp), grad())  # r = 1 everywhere
    # the actors thought action 2 of step 0 far less likely (r = e): clipped at 1.2, no gradient there
    behaviour = logp - torch.tensor([1.0, 0.0, 0.0])
    out = a3c_loss(logits, values, actions, returns, 0.0, 0.0, adv, clip=0.2, behaviour_logp=behaviour)
    r = torch.exp(logp - behaviour)
    by_hand = -(torch.minimum(r * adv, r.clamp(0.8, 1.2) * adv)).sum()
    torch.testing.assert_close(out["policy_loss"], by_hand)
    assert float(out["clipped"]) == pytest.approx(1 / 3)
    g = grad(clip=0.2, behaviour_logp=behaviour)
    assert torch.all(g[0] == 0) and torch.any(g[1] != 0)
