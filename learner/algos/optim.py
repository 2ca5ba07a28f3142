"""Optimizer pieces every algorithm shares: the thesis's element-wise gradient clipping (5.3),
one optimizer step at a scheduled learning rate, and loading an optimizer's checkpointed state.

Each optimizer updates all its parameters in one pass over them (Adam fused, RMSprop foreach):
with a few small tensors, one step per parameter costs more in dispatch than in arithmetic. On
this project's networks that is 10-20% of a DQN update on a CPU (BENCHMARKS.md)."""
from __future__ import annotations

import torch

from common.metric_names import Metric

LEARNING_RATE = Metric("charts/learning_rate", "the learning rate of the newest update (--dqn.lr to --dqn.lr_final, or "
                       "--a3c.lr to --a3c.lr_final, linearly over the budget)")


def clip_gradients(params, c: float) -> None:
    """Set each gradient element x to max(-c, min(x, c)) (thesis 5.3); c = 0 leaves them."""
    if c > 0:
        torch.nn.utils.clip_grad_value_(params, c, foreach=True)  # one pass over them all


def rmsprop(params, lr: float, alpha: float, eps: float) -> torch.optim.Optimizer:
    """The thesis's optimizer (5.4). PyTorch adds eps outside the square root of a mean square
    that starts at 0 (TensorFlow: inside, starting at 1), so keep eps small."""
    return torch.optim.RMSprop(params, lr=lr, alpha=alpha, eps=eps, foreach=True)


def adam(params, lr: float, eps: float) -> torch.optim.Optimizer:
    return torch.optim.Adam(params, lr=lr, eps=eps, fused=True)


IMPLEMENTATION = ("fused", "foreach", "capturable")  # how a step runs, not what it computes


def load(optimizer: torch.optim.Optimizer, state: dict) -> None:
    """Load a checkpoint's optimizer state, keeping this optimizer's own implementation: a
    checkpoint of a per-parameter step (an older one), or of another device's, resumes with
    the step this build makes (torch places the state's tensors by these flags)."""
    saved = state["param_groups"]
    if len(saved) == len(optimizer.param_groups):  # (otherwise torch says what does not fit)
        saved = [{**g, **{k: own[k] for k in IMPLEMENTATION if k in own}} for g, own in zip(saved, optimizer.param_groups)]
    optimizer.load_state_dict({**state, "param_groups": saved})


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
