"""LSTM-A3C's config section, [a3c]: `--a3c.field` flags, `cfg.a3c` (registered by plugin.py).
The thesis's values are the defaults; its optimiser settings are the ones every algorithm
shares (learner/algos/optim_config.py)."""
from __future__ import annotations

from dataclasses import dataclass

from common.config import Section, opt
from learner.algos import optim_config as optimiser


@dataclass
class A3CConfig(Section):
    """LSTM-A3C learning (thesis 4.2, 5.4; Mnih et al. 2016), with --run.algo a3c: one optimizer takes all updates."""

    rollout_steps: int = opt(5, "agent steps per rollout: gradients are applied every 5 observations (5.4)", min=1, max=1024)
    gamma: float = opt(0.99, "discount factor", min=0.0, max=1.0)
    lr: float = optimiser.lr()
    lr_final: float = optimiser.lr_final()
    rmsprop_alpha: float = optimiser.rmsprop_alpha()
    rmsprop_eps: float = optimiser.rmsprop_eps()
    entropy_beta: float = opt(0.01, "entropy regularization factor beta (5.4)", min=0.0)
    value_coef: float = opt(0.5, "scale of the critic's loss (5.4)", min=0.0)
    grad_clip: float = optimiser.grad_clip()
    optimizer: str = optimiser.optimizer("a3c")
    adam_eps: float = optimiser.adam_eps(1e-6)
    lstm_size: int = opt(256, "LSTM units after the convolutional trunk (4.2)", min=1, max=8192)
    batch_rollouts: int = opt(1, "rollouts applied as one update; 1 = the thesis's A3C, an update per rollout as it arrives; more is faster per rollout", min=1, max=1024)
    learning_starts: int = opt(0, "observations before the first update; rollouts before it are counted and dropped (0 = the thesis: learn from the first rollout; a number beyond the budget measures collection alone, tests/bench/race.py's collect-a3c)", min=0)
    exact_recompute: bool = opt(False, "recompute rollouts one time step at a time, bit for bit what actors of one game (--run.games_per_actor 1) computed (slower); false: the trunk over all of a batch's frames in one pass (the last bits differ)")
    normalize_input: bool = opt(False, "each input pixel at its running mean and standard deviation, kept by the learner's updates and sent with the weights (Sample Factory's normalize_input; not in the thesis): a static background goes to 0 and what moves stands out")
    normalize_advantages: bool = opt(False, "scale each update's policy-gradient advantages to mean 0 and standard deviation 1 (PPO and Sample Factory do; not in the thesis): rewards scaled small (basic's 0.01) no longer leave the entropy bonus in charge")
    max_policy_lag: int = opt(0, "drop rollouts whose weights are more than this many versions old; 0 keeps all", min=0)
    correction: str = opt("none", "off-policy correction of lagged rollouts: none (thesis A3C) or vtrace (IMPALA)", ["none", "vtrace"])
    vtrace_rho_bar: float = opt(1.0, "V-trace truncation of the importance weights rho", min=0.0)
    vtrace_c_bar: float = opt(1.0, "V-trace truncation of the trace coefficients c", min=0.0)
    clip: float = opt(0.0, "PPO's clipped surrogate objective (Schulman et al. 2017; Sample Factory's APPO): the "
                      "ratio of the learner's policy to the actor's, clipped to [1 - clip, 1 + clip], bounds how far "
                      "one batch moves the policy; 0 = off, A3C's policy gradient (the thesis)", min=0.0, max=1.0)
    passes: int = opt(1, "gradient steps over each batch of rollouts, each recomputing the policy and the targets; "
                      "1 = the thesis (more needs --a3c.clip to stay near the actors' policy)", min=1, max=32)

