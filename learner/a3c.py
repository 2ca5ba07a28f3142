"""LSTM-A3C updates (thesis 4.2, 5.4), applied rollout by rollout as they arrive.

For each rollout the learner recomputes the policy and values from the rollout's stored
initial LSTM state, bootstraps from the value of the state after it (not after a terminal; a
truncation bootstraps), and applies one RMSProp step that all actors' rollouts share.
"""
from __future__ import annotations

import torch

from common.config import A3CConfig
from common.networks import build_network
from common.schedules import linear
from learner.a3c_losses import a3c_loss, n_step_returns, vtrace
from learner.dqn import clip_gradients
from learner.rollouts import Rollout


class A3C:
    def __init__(self, cfg: A3CConfig, net: dict, budget: int, seed: int = 1):
        self.cfg, self.budget = cfg, budget
        torch.manual_seed(seed)
        self.model = build_network("a3c", dict(net, lstm_size=cfg.lstm_size))
        self.optimizer = torch.optim.RMSprop(self.model.parameters(), lr=cfg.lr, alpha=cfg.rmsprop_alpha,
                                             eps=cfg.rmsprop_eps)
        self.updates = 0
        self.dropped_stale = 0

    def learning_rate(self, observations: int) -> float:
        return linear(self.cfg.lr, self.cfg.lr_final, self.budget, observations)

    def fresh_enough(self, rollout: Rollout, version: int) -> bool:
        """Policy lag within --a3c.max_policy_lag (0: any lag is accepted)."""
        lag = version - rollout.policy_version
        return self.cfg.max_policy_lag == 0 or lag <= self.cfg.max_policy_lag

    def recompute(self, rollout: Rollout):
        """Logits (T, A) and values (T + 1 or T,) of the rollout under the current weights."""
        state = (torch.from_numpy(rollout.lstm_h), torch.from_numpy(rollout.lstm_c))
        logits, values, _ = self.model(torch.from_numpy(rollout.states)[:, None], state)
        return logits[:len(rollout.actions), 0], values[:, 0]

    def update(self, rollout: Rollout, observations: int) -> dict:
        t_len = len(rollout.actions)
        logits, values = self.recompute(rollout)
        actions = torch.from_numpy(rollout.actions)
        rewards = torch.from_numpy(rollout.rewards)
        bootstrap = torch.zeros(()) if rollout.terminal else values[t_len].detach()
        values = values[:t_len]
        pg_adv = None
        if self.cfg.correction == "vtrace":
            target_logp = torch.log_softmax(logits, -1).gather(1, actions[:, None]).squeeze(1).detach()
            vt = vtrace(torch.from_numpy(rollout.behaviour_logp), target_logp, rewards, values.detach(), bootstrap,
                        rollout.terminal, self.cfg.gamma, self.cfg.vtrace_rho_bar, self.cfg.vtrace_c_bar)
            returns, pg_adv = vt["vs"], vt["advantages"]
        else:
            returns = n_step_returns(rewards, bootstrap, rollout.terminal, self.cfg.gamma)
        out = a3c_loss(logits, values, actions, returns, self.cfg.entropy_beta, self.cfg.value_coef, pg_adv)
        lr = self.learning_rate(observations)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        self.optimizer.zero_grad(set_to_none=True)
        out["loss"].backward()
        clip_gradients(self.model.parameters(), self.cfg.grad_clip)
        self.optimizer.step()
        self.updates += 1
        n = float(t_len)
        return {"losses/policy_loss": float(out["policy_loss"].detach()) / n,
                "losses/value_loss": float(out["value_loss"].detach()) / n,
                "losses/entropy": float(out["entropy"].detach()) / n, "charts/learning_rate": lr}

    def state_dict(self) -> dict:
        return {"model": self.model.state_dict(), "optimizer": self.optimizer.state_dict(), "updates": self.updates}

    def load_state_dict(self, state: dict) -> None:
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.updates = int(state["updates"])
