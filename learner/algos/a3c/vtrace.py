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
        acc = torch.zeros((), dtype=values.dtype, device=values.device)
        vs_minus_v = torch.empty_like(values)
        for t in range(len(rewards) - 1, -1, -1):
            acc = deltas[t] + discounts[t] * cs[t] * acc
            vs_minus_v[t] = acc
        vs = values + vs_minus_v
        next_vs = torch.cat([vs[1:], bootstrap.reshape(1)])
        advantages = rhos * (rewards + discounts * next_vs - values)
    return {"vs": vs, "advantages": advantages, "rhos": rhos}


def vtrace_batch(behaviour_logp: torch.Tensor, target_logp: torch.Tensor, rewards: torch.Tensor, values: torch.Tensor,
                 bootstrap: torch.Tensor, lengths: torch.Tensor, terminal: torch.Tensor, gamma: float,
                 rho_bar: float = 1.0, c_bar: float = 1.0) -> dict:
    """vtrace of B rollouts at once: every tensor but the last three (T, B), padded past each
    rollout's length (lengths (B,)); bootstrap (B,) each rollout's V(s_T); terminal (B,) bool.
    One backward sweep over the time steps for the whole batch. Entries past a rollout's end
    are 0; per rollout, the numbers are vtrace's."""
    with torch.no_grad():
        steps = torch.arange(rewards.shape[0], device=rewards.device)[:, None]
        inside, last = steps < lengths, steps == lengths - 1
        ratios = torch.exp(target_logp - behaviour_logp)
        rhos, cs = ratios.clamp(max=rho_bar), ratios.clamp(max=c_bar)
        discounts = torch.where(last & terminal, 0.0, gamma).to(rewards.dtype)
        next_values = torch.where(last, bootstrap, torch.cat([values[1:], values[-1:]]))
        deltas = rhos * (rewards + discounts * next_values - values)
        acc = torch.zeros_like(bootstrap)
        vs_minus_v = torch.zeros_like(values)
        for t in range(rewards.shape[0] - 1, -1, -1):
            acc = torch.where(inside[t], deltas[t] + discounts[t] * cs[t] * torch.where(last[t], 0.0, acc), 0.0)
            vs_minus_v[t] = acc
        vs = torch.where(inside, values + vs_minus_v, 0.0)
        next_vs = torch.where(last, bootstrap, torch.cat([vs[1:], vs[-1:]]))
        advantages = torch.where(inside, rhos * (rewards + discounts * next_vs - values), 0.0)
    return {"vs": vs, "advantages": advantages, "rhos": torch.where(inside, rhos, 0.0)}
