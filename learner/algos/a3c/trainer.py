"""LSTM-A3C updates (thesis 4.2, 5.4), applied rollout by rollout as they arrive.

For each rollout the learner recomputes the policy and values from the rollout's stored
initial LSTM state, bootstraps from the value of the state after it (not after a terminal; a
truncation bootstraps), and applies one RMSProp step that all actors' rollouts share.
`--a3c.batch_rollouts B` applies B rollouts as one step instead (their losses summed, so one
step of B rollouts moves the weights about as far as B steps of one): the same forward pass
over a batch of B, for speed. The trunk sees all of a batch's frames in one pass (the last bits
then differ from the actor's numbers); `--a3c.exact_recompute` steps it one time step at a time,
bit for bit the actor's when the actor plays one game (several are one batch to it).

A3CTrainer is what the learner service drives: each chunk is a rollout, applied as an update
(A3C-style) as soon as a batch of them is waiting, unless its policy lag is over the limit.
"""
from __future__ import annotations

import numpy as np
import torch

from common import devices
from common.config import Config
from common.networks import build_network
from common.schedules import linear
from learner.algos import optim
from learner.algos.a3c import plugin
from learner.algos.a3c.config import A3CConfig
from learner.algos.a3c.losses import a3c_loss, n_step_returns_batch
from learner.algos.a3c.rollouts import Rollout, RolloutAssembler, host_batch
from learner.algos.a3c.vtrace import vtrace_batch
from learner.algos.base import Ingested, Progress, budget as run_budget
from learner.algos.feed import ToDevice
from learner.algos.group import shared_tensors
from learner.gate import Chunk
from protos.experience import ObsSpec

EPOCH_OBSERVATIONS = 800_000  # thesis 5.4: an epoch, in observations
EVAL_OBSERVATIONS = 100_000  # thesis 5.4: one evaluation, in observations


def describe(net: dict, cfg: A3CConfig) -> dict:
    """The network description of an A3C run: the trunk's, with the LSTM head (thesis 4.2);
    "normalize_input" only when it is on, so the thesis's description stays as it was."""
    net = {**net, "head": plugin.HEAD, "lstm_size": cfg.lstm_size}
    return {**net, "normalize_input": True} if cfg.normalize_input else net


def normalized(x: torch.Tensor | None, group=None) -> torch.Tensor | None:
    """x at mean 0 and standard deviation 1 (one value: centred only). group: a learner group,
    whose ranks' values together give the mean and deviation (x None: none on this rank)."""
    if group is None:
        x = x - x.mean()
        return x / (x.std() + 1e-8) if x.numel() > 1 else x
    mean, std, n = group.moments(x)
    if x is None:
        return None
    x = x - mean.to(x.dtype)
    return x / (std.to(x.dtype) + 1e-8) if n > 1 else x


class A3C:
    def __init__(self, cfg: A3CConfig, net: dict, budget: int, seed: int = 1,
                 device: devices.Resolved | None = None, amp: bool = False, group=None):
        """device: where the network, the optimizer and the update live (--run.device); amp:
        --run.amp (bfloat16 autocast, CUDA only); group: a learner group (learner/algos/group.py)
        whose ranks take each update together."""
        self.cfg, self.budget, self.group = cfg, budget, group
        self.resolved = device or devices.resolve("cpu")
        self.device = self.resolved.device
        self.to_device = ToDevice(self.device)
        self.amp = amp and self.resolved.cuda
        torch.manual_seed(seed)
        self.model = build_network(describe(net, cfg)).to(self.device)  # built on the CPU: the same start on every device
        self.optimizer = optim.make(self.model.parameters(), cfg)
        self.updates = 0

    def learning_rate(self, observations: int) -> float:
        return linear(self.cfg.lr, self.cfg.lr_final, self.budget, observations)

    def fresh_enough(self, rollout: Rollout, version: int) -> bool:
        """Policy lag within --a3c.max_policy_lag (0: any lag is accepted)."""
        lag = version - rollout.policy_version
        return self.cfg.max_policy_lag == 0 or lag <= self.cfg.max_policy_lag

    def recompute(self, rollout: Rollout):
        """Logits (T, A) and values (T + 1 or T,) of one rollout under the current weights."""
        logits, values = self._forward([rollout])
        return logits[:len(rollout.actions), 0], values[:len(rollout.states), 0]

    def _forward(self, rollouts: list, b: dict | None = None):
        """Logits (T + 1, B, A) and values (T + 1, B) of rollouts padded to the longest; each
        starts from its own stored LSTM state. Padding past a rollout's end is never read.
        b: the batch's tensors on the device (host_batch). The trunk sees only the real frames
        (a learned policy's rollouts on `basic` are half padding), unless
        --a3c.exact_recompute steps it through time as the actor did."""
        b = self.to_device(host_batch(rollouts)) if b is None else b
        state = (b["lstm_h"], b["lstm_c"])
        with devices.autocast(self.resolved, self.amp):
            if not self.cfg.exact_recompute:
                logits, values = self.model.sequences(b["states"], [len(r.states) for r in rollouts], state)
            else:
                longest = max(len(r.states) for r in rollouts)
                states = np.zeros((longest, len(rollouts), *rollouts[0].states.shape[1:]), np.uint8)
                for i, r in enumerate(rollouts):
                    states[:len(r.states), i] = r.states
                logits, values, _ = self.model(self.to_device({"states": states})["states"], state)
        return logits.float(), values.float()

    def losses(self, rollouts: list, b: dict | None = None, observe: bool = True) -> dict:
        """The A3C loss terms of rollouts, summed over all their steps (a3c_loss). The whole
        batch is one copy to the device, one trunk pass, one LSTM call over the padded
        sequences and one backward sweep for the targets; the steps are then taken rollout
        after rollout, as they were sent. b: the batch on the device already (a later pass);
        observe: fold its frames into the input statistics (the first pass only)."""
        b = self.to_device(host_batch(rollouts)) if b is None else b
        if self.cfg.normalize_input and observe:  # the rollouts' own frames, not the batch's padding
            self.model.trunk.observe(b["states"], None if self.group is None else self.group.reduce)
        logits, values = self._forward(rollouts, b)
        steps = b["rewards"].shape[0]
        lengths, terminal = b["lengths"], b["terminal"]
        logits, values = logits[:steps + 1], values[:steps + 1]
        # V(s_T) of each rollout (its state after the last step), 0 after a terminal
        last = lengths.clamp(max=values.shape[0] - 1)[None]
        bootstrap = torch.where(terminal, 0.0, values.detach().gather(0, last)[0])
        logits, values = logits[:steps], values[:steps]
        if self.cfg.correction == "vtrace":
            target_logp = torch.log_softmax(logits, -1).gather(2, b["actions"][..., None]).squeeze(2).detach()
            vt = vtrace_batch(b["behaviour_logp"], target_logp, b["rewards"], values.detach(), bootstrap, lengths,
                              terminal, self.cfg.gamma, self.cfg.vtrace_rho_bar, self.cfg.vtrace_c_bar)
            returns, pg_adv = vt["vs"], vt["advantages"]
        else:
            returns, pg_adv = n_step_returns_batch(b["rewards"], bootstrap, lengths, self.cfg.gamma), None
        order = b["order"]  # each rollout's steps, rollout after rollout: (B, T) flattened, padding left out

        def taken(x):
            return x.transpose(0, 1).reshape(-1, *x.shape[2:]).index_select(0, order)

        logits, values, actions, returns = taken(logits), taken(values), taken(b["actions"]), taken(returns)
        pg_adv = None if pg_adv is None else taken(pg_adv)
        if self.cfg.normalize_advantages:
            if pg_adv is None:
                pg_adv = (returns - values).detach()
            pg_adv = normalized(pg_adv, self.group)
        behaviour = taken(b["behaviour_logp"])
        out = a3c_loss(logits, values, actions, returns, self.cfg.entropy_beta, self.cfg.value_coef, pg_adv,
                       self.cfg.clip, behaviour)
        with torch.no_grad():  # log pi/mu of each action taken: how far the learner's policy is from the actor's
            target = torch.log_softmax(logits, -1).gather(1, actions[:, None]).squeeze(1)
            out["log_ratio"] = target - behaviour
        return out

    def update(self, rollouts, observations: int) -> dict:
        """One RMSProp step from one rollout or a list of them; its figures as floats."""
        return {k: float(v) for k, v in self.step(rollouts, observations).items()}

    def step(self, rollouts, observations: int) -> dict:
        """One step; its figures stay tensors on the device (read when a metrics row asks: on a
        GPU, reading one waits for the update). In a group, every rank passes the group's
        observations (the learning rate is one); the losses are sums, so the group's gradient is
        the sum of the ranks'."""
        rollouts = [rollouts] if isinstance(rollouts, Rollout) else list(rollouts)
        lr = self.learning_rate(observations)
        n = float(sum(len(r.actions) for r in rollouts))
        b = self.to_device(host_batch(rollouts))
        first = None
        for i in range(self.cfg.passes):  # --a3c.passes: each recomputes the policy, the values and the targets
            out = self.losses(rollouts, b, observe=i == 0)
            first = out if first is None else first
            if optim.step(self.optimizer, out["loss"], lr, self.cfg.grad_clip, self.group, n, mean=False):
                self.updates += 1
        log_ratio = first["log_ratio"]  # before this batch's first step: the actors' lag alone
        figures = {"losses/policy_loss": out["policy_loss"].detach() / n,
                   "losses/value_loss": out["value_loss"].detach() / n,
                   "losses/entropy": out["entropy"].detach() / n, "charts/learning_rate": lr,
                   # the actors' policy against the learner's, over the batch's actions: about 0 when
                   # the learner recomputes what the actors computed and the weights have not moved since
                   "offpolicy/log_ratio_abs": log_ratio.abs().mean(), "offpolicy/log_ratio_max": log_ratio.abs().max()}
        if "clipped" in out:  # the last pass's: how much of the batch the clip held back
            figures["losses/clip_fraction"] = out["clipped"]
        return figures

    def idle_step(self, observations: int) -> bool:
        """A rank of a group with no rollouts takes its part in the group's update (the same
        collectives as step's, contributing nothing); returns whether the group stepped."""
        if self.cfg.normalize_input:
            self.model.trunk.observe(None, self.group.reduce)
        stepped = False
        for _ in range(self.cfg.passes):  # as many rounds of collectives as a rank with a batch takes
            if self.cfg.normalize_advantages:
                normalized(None, self.group)
            if optim.step(self.optimizer, None, self.learning_rate(observations), self.cfg.grad_clip, self.group,
                          mean=False):
                self.updates += 1
                stepped = True
        return stepped

    def tensors(self) -> list:
        """What every rank of a group holds equal (Group.align)."""
        return shared_tensors((self.model,), self.optimizer)

    def state_dict(self) -> dict:
        return {"model": self.model.state_dict(), "optimizer": self.optimizer.state_dict(), "updates": self.updates}

    def load_state_dict(self, state: dict) -> None:
        self.model.load_state_dict(state["model"])
        optim.load(self.optimizer, state["optimizer"])
        self.updates = int(state["updates"])


class A3CTrainer:
    def __init__(self, cfg: Config, net: dict, spec: ObsSpec, resolved: devices.Resolved):
        """resolved: the learner's device, resolved once (learner/placement.py)."""
        self.cfg = cfg.a3c
        self.algo = A3C(cfg.a3c, net, run_budget(cfg.run, EPOCH_OBSERVATIONS), cfg.run.seed, resolved, cfg.run.amp)
        self.assembler = RolloutAssembler(spec)
        self.last_losses: dict = {}
        self.stale = 0  # rollouts dropped for policy lag
        self.unlearned = 0  # rollouts dropped before --a3c.learning_starts
        self.pending: list = []  # fresh rollouts waiting for a batch of --a3c.batch_rollouts

    model = property(lambda self: self.algo.model)
    updates = property(lambda self: self.algo.updates)

    def ingest(self, chunk: Chunk, at: Progress) -> Ingested:
        """Assemble the rollout; one too old, or before learning starts, is dropped but still
        counts as collected."""
        rollout, tail = self.assembler.add(chunk)
        if at.observations < self.cfg.learning_starts:
            self.unlearned += 1
        elif self.algo.fresh_enough(rollout, at.version):
            self.pending.append(rollout)
        else:
            self.stale += 1
        return Ingested(len(rollout.actions), tail)

    def train(self, at: Progress) -> bool:
        """Apply every full batch of waiting rollouts (one update per rollout by default): the
        service reads experience only as fast as this applies it."""
        trained = False
        while len(self.pending) >= self.cfg.batch_rollouts:
            batch, self.pending = self.pending[:self.cfg.batch_rollouts], self.pending[self.cfg.batch_rollouts:]
            self.last_losses = self.algo.step(batch, at.observations)
            trained = True
        return trained

    # -- in a learner group (learner/lockstep.py): every rank calls these at the same turns ----
    def grouped(self, group) -> None:
        self.algo.group = group
        self.may_ingest = self._paced_in_group  # (a single learner drains every batch each turn: no pace)

    def _paced_in_group(self, at: Progress, live_actors: int) -> bool:
        """In a group a rank applies one batch a turn: it reads on while it holds less than two
        (one waiting, one filling), and then its actors wait for credit, as DQN's replay ratio
        makes them."""
        return len(self.pending) < 2 * self.cfg.batch_rollouts

    def wants_update(self, at: Progress) -> bool:
        """This rank has a batch of rollouts waiting (the group updates if any rank has)."""
        return len(self.pending) >= self.cfg.batch_rollouts

    def align(self) -> float:
        return self.algo.group.align(self.algo.tensors())

    def group_round(self, at: Progress) -> bool:
        """This rank's part of the group's update: its waiting batch, or an idle step."""
        if len(self.pending) >= self.cfg.batch_rollouts:
            batch, self.pending = self.pending[:self.cfg.batch_rollouts], self.pending[self.cfg.batch_rollouts:]
            self.last_losses = self.algo.step(batch, at.observations)
            return True
        return self.algo.idle_step(at.observations)

    def metrics(self) -> dict:
        return {"experience/rollouts_dropped_for_lag": self.stale, "experience/rollouts_before_learning": self.unlearned,
                "device/host_to_device_mb": self.algo.to_device.bytes / 2**20,
                **{k: float(v) for k, v in self.last_losses.items()}}

    def state_dict(self) -> dict:
        return self.algo.state_dict()

    def load_state_dict(self, state: dict) -> None:
        self.algo.load_state_dict(state)
