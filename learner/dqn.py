"""DQN (thesis 4.1, 5.3, 5.4): pure loss functions and the learner's update step."""
from __future__ import annotations

import torch
import torch.nn.functional as F

from common.config import Config
from common.networks import build_network
from common.schedules import linear


def td_targets(next_q_target: torch.Tensor, rewards: torch.Tensor, terminals: torch.Tensor,
               gamma: float) -> torch.Tensor:
    """r + gamma * max_a' Q_target(s', a'), without the bootstrap at a terminal state (a
    truncated state is not terminal and is bootstrapped)."""
    return rewards + gamma * (1.0 - terminals.float()) * next_q_target.max(dim=1).values


def dqn_loss(q: torch.Tensor, actions: torch.Tensor, targets: torch.Tensor, kind: str = "mse") -> torch.Tensor:
    chosen = q.gather(1, actions.long().unsqueeze(1)).squeeze(1)
    if kind == "huber":
        return F.smooth_l1_loss(chosen, targets)
    return 0.5 * F.mse_loss(chosen, targets)


def clip_gradients(params, c: float) -> None:
    """Set each gradient element x to max(-c, min(x, c)) (thesis 5.3)."""
    if c > 0:
        for p in params:
            if p.grad is not None:
                p.grad.clamp_(-c, c)


class DQN:
    def __init__(self, cfg: Config, net: dict):
        self.cfg, self.d = cfg, cfg.dqn
        torch.manual_seed(cfg.run.seed)
        self.online = build_network("dqn", net)
        self.target = build_network("dqn", net)
        self.target.load_state_dict(self.online.state_dict())
        self.target.requires_grad_(False)  # (the networks have no buffers: parameters are the state)
        self.optimizer = torch.optim.RMSprop(self.online.parameters(), lr=self.d.lr, alpha=self.d.rmsprop_alpha,
                                             eps=self.d.rmsprop_eps)
        self.updates = 0

    def learning_rate(self, observations: int) -> float:
        """Decays linearly from lr to lr_final over the run's observation budget (5.3)."""
        return linear(self.d.lr, self.d.lr_final, self.cfg.run.budget(), observations)

    def epsilon(self, frames_since_learning_start: int | None) -> float:
        """1.0 until learning starts, then annealed over epsilon_anneal_frames (5.4)."""
        if frames_since_learning_start is None:
            return self.d.epsilon_start
        return linear(self.d.epsilon_start, self.d.epsilon_final, self.d.epsilon_anneal_frames,
                      frames_since_learning_start)

    def update(self, batch: dict, observations: int) -> dict:
        states = torch.from_numpy(batch["states"])
        next_states = torch.from_numpy(batch["next_states"])
        actions = torch.from_numpy(batch["actions"])
        rewards = torch.from_numpy(batch["rewards"])
        terminals = torch.from_numpy(batch["terminals"])
        with torch.no_grad():
            targets = td_targets(self.target(next_states), rewards, terminals, self.d.gamma)
        q = self.online(states)
        loss = dqn_loss(q, actions, targets, self.d.loss)
        lr = self.learning_rate(observations)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        clip_gradients(self.online.parameters(), self.d.grad_clip)
        self.optimizer.step()
        self.updates += 1
        if self.updates % self.d.target_update_period == 0:
            self.sync_target()
        return {"losses/td_loss": float(loss.detach()), "losses/q_values": float(q.detach().mean()), "charts/learning_rate": lr}

    @torch.no_grad()
    def sync_target(self) -> None:
        """Copy the online weights into the target network, in place (cheap enough for the
        thesis's sync after every update)."""
        torch._foreach_copy_(list(self.target.parameters()), list(self.online.parameters()))

    def state_dict(self) -> dict:
        return {"online": self.online.state_dict(), "target": self.target.state_dict(),
                "optimizer": self.optimizer.state_dict(), "updates": self.updates}

    def load_state_dict(self, state: dict) -> None:
        self.online.load_state_dict(state["online"])
        self.target.load_state_dict(state["target"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.updates = int(state["updates"])
