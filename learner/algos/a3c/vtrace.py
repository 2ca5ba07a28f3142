"""V-trace (Espeholt et al. 2018, IMPALA eq. 1): off-policy targets and policy-gradient
advantages for a rollout the actors played with older weights, a pure function of tensors
shaped [T] for one rollout of T agent steps.

Conventions (as losses.py): `bootstrap` is V(s_T), the value of the state after the rollout;
`terminal` says the rollout's last step ended the game (no bootstrap).
"""
from __future__ import annotations

import torch


def vtrace(behaviour_logp: torch.Tensor, target_logp: torch.Tensor, rewards: torch.Tensor, values: torch.Tensor,
           bootstrap: torch.Tensor, terminal: bool, gamma: float, rho_bar: float = 1.0, c_bar: float = 1.0) -> dict:
    """V-trace targets v_s and policy-gradient advantages for an off-policy rollout (IMPALA,
    eq. 1): rho_t = min(rho_bar, pi/mu), c_t = min(c_bar, pi/mu),
    v_s = V(x_s) + sum_t gamma^(t-s) (prod_{i<t} c_i) rho_t delta_t, with delta_t =
    rho-free TD error r_t + gamma V(x_{t+1}) - V(x_t). No gradient flows through the targets."""
    with torch.no_grad():
        ratios = torch.exp(target_logp - behaviour_logp)
        rhos, cs = ratios.clamp(max=rho_bar), ratios.clamp(max=c_bar)
        discounts = torch.full_like(rewards, gamma)
        if terminal:
            discounts[-1] = 0.0
        next_values = torch.cat([values[1:], bootstrap.reshape(1)])
        deltas = rhos * (rewards + discounts * next_values - values)
        acc = torch.zeros((), dtype=values.dtype)
        vs_minus_v = torch.empty_like(values)
        for t in range(len(rewards) - 1, -1, -1):
            acc = deltas[t] + discounts[t] * cs[t] * acc
            vs_minus_v[t] = acc
        vs = values + vs_minus_v
        next_vs = torch.cat([vs[1:], bootstrap.reshape(1)])
        advantages = rhos * (rewards + discounts * next_vs - values)
    return {"vs": vs, "advantages": advantages, "rhos": rhos}
