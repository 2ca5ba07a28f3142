"""Advantage actor-critic losses (thesis 4.2, 5.4; Mnih et al. 2016), as pure functions of
tensors shaped [T] for one rollout of T agent steps (V-trace is in vtrace.py).

Conventions: `bootstrap` is V(s_T), the value of the state after the rollout; `terminal` says
the rollout's last step ended the game (no bootstrap); a truncated rollout bootstraps.
"""
from __future__ import annotations

import torch


def n_step_returns(rewards: torch.Tensor, bootstrap: torch.Tensor, terminal: bool, gamma: float) -> torch.Tensor:
    """R_t = r_t + gamma * R_{t+1}, with R_T = V(s_T), or 0 after a terminal step."""
    ret = torch.zeros((), dtype=rewards.dtype, device=rewards.device) if terminal else bootstrap.detach().reshape(())
    out = torch.empty_like(rewards)
    for t in range(len(rewards) - 1, -1, -1):
        ret = rewards[t] + gamma * ret
        out[t] = ret
    return out


def n_step_returns_batch(rewards: torch.Tensor, bootstrap: torch.Tensor, lengths: torch.Tensor,
                         gamma: float) -> torch.Tensor:
    """n_step_returns of B rollouts at once: rewards (T, B) padded past each rollout's length
    (lengths (B,)), bootstrap (B,) each rollout's V(s_T), 0 after a terminal. One backward
    sweep over the time steps for the whole batch (a few kernels a step on a GPU, not a few per
    rollout and step); entries past a rollout's end are 0. Per rollout, the numbers are
    n_step_returns's."""
    steps = torch.arange(rewards.shape[0], device=rewards.device)[:, None]
    inside, last = steps < lengths, steps == lengths - 1
    out = torch.zeros_like(rewards)
    ret = torch.zeros_like(bootstrap)
    for t in range(rewards.shape[0] - 1, -1, -1):
        ret = torch.where(inside[t], rewards[t] + gamma * torch.where(last[t], bootstrap, ret), ret)
        out[t] = torch.where(inside[t], ret, out[t])
    return out


def a3c_loss(logits: torch.Tensor, values: torch.Tensor, actions: torch.Tensor, returns: torch.Tensor,
             entropy_beta: float = 0.01, value_coef: float = 0.5, pg_advantages: torch.Tensor | None = None,
             clip: float = 0.0, behaviour_logp: torch.Tensor | None = None) -> dict:
    """Policy gradient with the advantage R - V (no gradient through the baseline; or the
    given pg_advantages, e.g. V-trace's), the critic's squared error to the returns scaled by
    value_coef, minus entropy_beta times the policy entropy. With clip > 0 the policy term is
    PPO's clipped surrogate instead, -min(r A, clip(r, 1 - clip, 1 + clip) A) with r the ratio
    of the policy to the behaviour policy (behaviour_logp, the actors'); its gradient at r = 1
    is the plain term's. `clipped`: the share of steps whose ratio was outside the bounds."""
    log_probs = torch.log_softmax(logits, dim=-1)
    chosen = log_probs.gather(-1, actions.long().unsqueeze(-1)).squeeze(-1)
    advantages = returns - values
    pg = (advantages if pg_advantages is None else pg_advantages).detach()
    out = {}
    if clip > 0:
        ratio = torch.exp(chosen - behaviour_logp.detach())
        policy_loss = -torch.minimum(ratio * pg, ratio.clamp(1.0 - clip, 1.0 + clip) * pg).sum()
        out["clipped"] = ((ratio - 1.0).abs() > clip).float().mean().detach()
    else:
        policy_loss = -(chosen * pg).sum()
    value_loss = 0.5 * (advantages ** 2).sum()
    entropy = -(log_probs.exp() * log_probs).sum(-1).sum()
    total = policy_loss + value_coef * value_loss - entropy_beta * entropy
    return {"loss": total, "policy_loss": policy_loss, "value_loss": value_loss, "entropy": entropy, **out}
