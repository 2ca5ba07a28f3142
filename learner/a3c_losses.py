"""Advantage actor-critic losses (thesis 4.2, 5.4; Mnih et al. 2016) and V-trace (Espeholt et
al. 2018), as pure functions of tensors shaped [T] for one rollout of T agent steps.

Conventions: `bootstrap` is V(s_T), the value of the state after the rollout; `terminal` says
the rollout's last step ended the game (no bootstrap); a truncated rollout bootstraps.
"""
from __future__ import annotations

import torch


def n_step_returns(rewards: torch.Tensor, bootstrap: torch.Tensor, terminal: bool, gamma: float) -> torch.Tensor:
    """R_t = r_t + gamma * R_{t+1}, with R_T = V(s_T), or 0 after a terminal step."""
    ret = torch.zeros((), dtype=rewards.dtype) if terminal else bootstrap.detach().reshape(())
    out = torch.empty_like(rewards)
    for t in range(len(rewards) - 1, -1, -1):
        ret = rewards[t] + gamma * ret
        out[t] = ret
    return out


def a3c_loss(logits: torch.Tensor, values: torch.Tensor, actions: torch.Tensor, returns: torch.Tensor,
             entropy_beta: float = 0.01, value_coef: float = 0.5, pg_advantages: torch.Tensor | None = None) -> dict:
    """Policy gradient with the advantage R - V (no gradient through the baseline; or the
    given pg_advantages, e.g. V-trace's), the critic's squared error to the returns scaled by
    value_coef, minus entropy_beta times the policy entropy."""
    log_probs = torch.log_softmax(logits, dim=-1)
    chosen = log_probs.gather(-1, actions.long().unsqueeze(-1)).squeeze(-1)
    advantages = returns - values
    pg = advantages if pg_advantages is None else pg_advantages
    policy_loss = -(chosen * pg.detach()).sum()
    value_loss = 0.5 * (advantages ** 2).sum()
    entropy = -(log_probs.exp() * log_probs).sum(-1).sum()
    total = policy_loss + value_coef * value_loss - entropy_beta * entropy
    return {"loss": total, "policy_loss": policy_loss, "value_loss": value_loss, "entropy": entropy}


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
