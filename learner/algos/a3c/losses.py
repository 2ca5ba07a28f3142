"""Advantage actor-critic losses (thesis 4.2, 5.4; Mnih et al. 2016), as pure functions of
tensors shaped [T] for one rollout of T agent steps (V-trace is in vtrace.py).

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
