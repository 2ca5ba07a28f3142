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


def step(optimizer: torch.optim.Optimizer, loss: torch.Tensor, lr: float, clip: float) -> None:
    """One step down `loss` at learning rate `lr`, its gradients clipped element-wise to clip."""
    for group in optimizer.param_groups:
        group["lr"] = lr
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    clip_gradients((p for g in optimizer.param_groups for p in g["params"]), clip)
    optimizer.step()
