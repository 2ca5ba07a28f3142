"""DQN's update step (thesis 4.1, 5.3): the online and target networks, their optimizer, one
update from a batch (TD targets, double or not, from losses.py), the learning rate's decay over
the run's budget and the target's sync, and the epsilon of 5.4 as a function of the frames since
learning started (exploration.py keeps when that was). In a learner group
(learner/algos/group.py) its updates reduce over the group's ranks."""
from __future__ import annotations

import torch

from common import devices
from common.config import Config
from common.networks import build_network
from common.schedules import linear
from learner.algos import optim
from learner.algos.base import budget
from learner.algos.dqn import plugin  # noqa: F401 - DQN's heads, which build_network finds
from learner.algos.dqn.config import DQNConfig
from learner.algos.dqn.losses import chosen_q, dqn_loss, double_td_targets, td_targets
from learner.algos.feed import ToDevice
from learner.algos.group import shared_tensors

EPOCH_OBSERVATIONS = 50_000  # thesis 5.4: an epoch, in observations
EVAL_OBSERVATIONS = 10_000  # thesis 5.4: one evaluation, in observations


def describe(net: dict, cfg: DQNConfig) -> dict:
    """The network description of a DQN run: the trunk's, with a Q head or a dueling one;
    "normalize_input" only when it is on, so the thesis's description stays as it was."""
    net = {**net, "head": "dueling" if cfg.dueling else "q"}
    return {**net, "normalize_input": True} if cfg.normalize_input else net


class DQN:
    def __init__(self, cfg: Config, net: dict, device: devices.Resolved | None = None, group=None):
        """device: where the networks, the optimizer and the update live (--run.device); group:
        a learner group (learner/algos/group.py) whose ranks take each update together."""
        self.cfg, self.d, self.group = cfg, cfg.dqn, group
        self.budget = budget(cfg.run, EPOCH_OBSERVATIONS)
        self.resolved = device or devices.resolve("cpu")
        self.device = self.resolved.device
        self.to_device = ToDevice(self.device)
        self.amp = cfg.run.amp and self.resolved.cuda
        if self.amp:  # a batch's shapes never change here: let cuDNN pick its fastest kernels once
            torch.backends.cudnn.benchmark = True
        torch.manual_seed(cfg.run.seed)
        net = describe(net, self.d)
        self.online = build_network(net).to(self.device)  # built on the CPU first: the same initial weights on every device
        self.target = build_network(net).to(self.device)
        self.target.load_state_dict(self.online.state_dict())
        self.target.requires_grad_(False)  # (the networks have no buffers: parameters are the state)
        self.optimizer = optim.make(self.online.parameters(), self.d)
        self.updates = 0
        self.td_errors = None  # the last prioritized update's TD errors (a tensor on the device)

    def learning_rate(self, observations: int) -> float:
        """Decays linearly from lr to lr_final over the run's observation budget (5.3)."""
        return linear(self.d.lr, self.d.lr_final, self.budget, observations)

    def epsilon(self, frames_since_learning_start: int | None) -> float:
        """1.0 until learning starts, then annealed over epsilon_anneal_frames (5.4)."""
        if frames_since_learning_start is None:
            return self.d.epsilon_start
        return linear(self.d.epsilon_start, self.d.epsilon_final, self.d.epsilon_anneal_frames,
                      frames_since_learning_start)

    def update(self, batch: dict, observations: int) -> dict:
        """One update from a batch of numpy arrays (or tensors on the device); its figures as floats."""
        return {k: float(v) for k, v in self.step(self.to_device(batch), observations).items()}

    def step(self, batch: dict, observations: int) -> dict:
        """One update from a batch of tensors on the device. Its figures stay tensors there: on a
        GPU, reading one waits for the update, so they are read when a metrics row asks. In a
        group, every rank passes the group's observations (the learning rate is one)."""
        states, next_states = batch["states"], batch["next_states"]
        actions, rewards, terminals = batch["actions"], batch["rewards"], batch["terminals"]
        gamma = batch["discounts"] if "discounts" in batch else self.d.gamma  # n-step: gamma^k
        with torch.no_grad(), devices.autocast(self.resolved, self.amp):
            next_inputs = self.online.trunk.inputs(next_states)  # one copy for both networks
            next_target = self.target(next_inputs).float()
            if self.d.double:
                targets = double_td_targets(self.online(next_inputs).float(), next_target, rewards, terminals, gamma)
            else:
                targets = td_targets(next_target, rewards, terminals, gamma)
        reduce = None if self.group is None else self.group.reduce
        self.online.trunk.observe(states, reduce)  # --dqn.normalize_input: the statistics of what it trains on
        with devices.autocast(self.resolved, self.amp):
            q = self.online(states).float()
        weights = batch.get("weights")  # prioritized replay's importance weights
        loss = dqn_loss(q, actions, targets, self.d.loss, weights)
        if weights is not None:
            self.td_errors = (chosen_q(q, actions) - targets).detach()
        lr = self.learning_rate(observations)
        self._stepped(optim.step(self.optimizer, loss, lr, self.d.grad_clip, self.group, len(actions)))
        return {"losses/td_loss": loss.detach(), "losses/q_values": q.detach().mean(), "charts/learning_rate": lr}

    def idle_step(self, observations: int) -> bool:
        """A rank of a group with no batch takes its part in the group's update (the same
        collectives as step's, contributing nothing); returns whether the group stepped."""
        self.online.trunk.observe(None, self.group.reduce)
        stepped = optim.step(self.optimizer, None, self.learning_rate(observations), self.d.grad_clip, self.group)
        self._stepped(stepped)
        return stepped

    def tensors(self) -> list:
        """What every rank of a group holds equal (Group.align)."""
        return shared_tensors((self.online, self.target), self.optimizer)

    def _stepped(self, stepped: bool) -> None:
        if stepped:
            self.updates += 1
            if self.updates % self.d.target_update_period == 0:
                self.sync_target()

    @torch.no_grad()
    def sync_target(self) -> None:
        """Copy the online weights, and buffers such as the input statistics, into the target
        network, in place (cheap enough for the thesis's sync after every update)."""
        torch._foreach_copy_(list(self.target.parameters()), list(self.online.parameters()))
        if (buffers := list(self.online.buffers())):
            torch._foreach_copy_(list(self.target.buffers()), buffers)

    def state_dict(self) -> dict:
        return {"online": self.online.state_dict(), "target": self.target.state_dict(),
                "optimizer": self.optimizer.state_dict(), "updates": self.updates}

    def load_state_dict(self, state: dict) -> None:
        self.online.load_state_dict(state["online"])
        self.target.load_state_dict(state["target"])
        optim.load(self.optimizer, state["optimizer"])
        self.updates = int(state["updates"])
