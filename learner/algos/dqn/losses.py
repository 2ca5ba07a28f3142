"""DQN's losses (thesis 4.1; van Hasselt et al. 2016 for the double targets), pure functions of
tensors shaped [batch] and [batch, actions]."""
from __future__ import annotations

import torch
import torch.nn.functional as F


def td_targets(next_q_target: torch.Tensor, rewards: torch.Tensor, terminals: torch.Tensor,
               gamma) -> torch.Tensor:
    """r + gamma * max_a' Q_target(s', a'), without the bootstrap at a terminal state (a
    truncated state is not terminal and is bootstrapped). For n-step returns r is the
    discounted sum and gamma a tensor of each transition's gamma^k."""
    return rewards + gamma * (1.0 - terminals.float()) * next_q_target.max(dim=1).values


def double_td_targets(next_q_online: torch.Tensor, next_q_target: torch.Tensor, rewards: torch.Tensor,
                      terminals: torch.Tensor, gamma) -> torch.Tensor:
    """r + gamma * Q_target(s', argmax_a' Q_online(s', a')): the online network picks the next
    action and the target network values it (van Hasselt et al. 2016), which curbs the max
    operator's overestimation."""
    best = next_q_online.argmax(dim=1, keepdim=True)
    return rewards + gamma * (1.0 - terminals.float()) * next_q_target.gather(1, best).squeeze(1)


def chosen_q(q: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
    return q.gather(1, actions.long().unsqueeze(1)).squeeze(1)


def dqn_loss(q: torch.Tensor, actions: torch.Tensor, targets: torch.Tensor, kind: str = "mse",
             weights: torch.Tensor | None = None) -> torch.Tensor:
    """The TD loss, the batch's mean; with `weights` (prioritized replay's importance weights)
    the mean of each transition's loss times its weight."""
    chosen = chosen_q(q, actions)
    if weights is not None:
        each = F.smooth_l1_loss(chosen, targets, reduction="none") if kind == "huber" else 0.5 * (chosen - targets) ** 2
        return (each * weights).mean()
    if kind == "huber":
        return F.smooth_l1_loss(chosen, targets)
    return 0.5 * F.mse_loss(chosen, targets)
