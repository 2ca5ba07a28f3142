"""Optimizer pieces every algorithm shares: the thesis's element-wise gradient clipping (5.3)
and one optimizer step at a scheduled learning rate."""
from __future__ import annotations

import torch


def clip_gradients(params, c: float) -> None:
    """Set each gradient element x to max(-c, min(x, c)) (thesis 5.3); c = 0 leaves them."""
    if c > 0:
        for p in params:
            if p.grad is not None:
                p.grad.clamp_(-c, c)


def rmsprop(params, lr: float, alpha: float, eps: float) -> torch.optim.Optimizer:
    """The thesis's optimizer (5.4). PyTorch adds eps outside the square root of a mean square
    that starts at 0 (TensorFlow: inside, starting at 1), so keep eps small."""
    return torch.optim.RMSprop(params, lr=lr, alpha=alpha, eps=eps)


def adam(params, lr: float, eps: float) -> torch.optim.Optimizer:
    return torch.optim.Adam(params, lr=lr, eps=eps)


def make(params, cfg) -> torch.optim.Optimizer:
    """The optimizer an algorithm's config section names: its `optimizer` (rmsprop or adam),
    `lr`, `rmsprop_alpha`, `rmsprop_eps` and `adam_eps`."""
    if cfg.optimizer == "adam":
        return adam(params, cfg.lr, cfg.adam_eps)
    return rmsprop(params, cfg.lr, cfg.rmsprop_alpha, cfg.rmsprop_eps)


def step(optimizer: torch.optim.Optimizer, loss: torch.Tensor | None, lr: float, clip: float,
         group=None, weight: float = 1.0, mean: bool = True) -> bool:
    """One step down `loss` at learning rate `lr`, its gradients clipped element-wise to clip.
    group: a learner group (learner/algos/group.py): the gradient is first the group's, with this
    rank's `weight` (its batch's size for a mean loss, `mean`; loss None: no batch here, weight
    0), and the step is taken only if some rank had a batch. Returns whether a step was taken."""
    for g in optimizer.param_groups:
        g["lr"] = lr
    optimizer.zero_grad(set_to_none=True)
    params = [p for g in optimizer.param_groups for p in g["params"]]
    if loss is not None:
        loss.backward()
    if group is not None and not group.gradients(params, weight if loss is not None else 0.0, mean):
        return False
    clip_gradients(params, clip)
    optimizer.step()
    return True
