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
