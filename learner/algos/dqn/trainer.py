"""DQN (thesis 4.1, 5.3, 5.4): the update step, and the trainer the learner service drives
(replay memory, replay ratio, epsilon schedule). The losses are in losses.py."""
from __future__ import annotations

import json
import logging

import torch

from common import devices
from common.config import Config, ConfigError
from common.networks import build_network
from common.schedules import linear
from learner.algos import optim
from learner.algos.base import Ingested, Progress, budget
from learner.algos.dqn import plugin  # noqa: F401 - DQN's heads, which build_network finds
from learner.algos.dqn.assembler import Assembler
from learner.algos.dqn.compressed_replay import CompressedReplayMemory
from learner.algos.dqn.config import DQNConfig
from learner.algos.dqn.device_replay import DeviceReplayMemory
from learner.algos.dqn.losses import chosen_q, dqn_loss, double_td_targets, td_targets
from learner.algos.dqn.priorities import Priorities
from learner.algos.dqn.replay import ReplayMemory
from learner.algos.feed import Prefetch, ToDevice
from learner.algos.group import shared_tensors
from learner.gate import Chunk
from protos.experience import ObsSpec

log = logging.getLogger("learner")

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


class DQNTrainer:
    """Chunks become replay transitions; updates sample the replay at the replay ratio, and
    exploration follows one epsilon schedule driven by the global frame count."""

    def __init__(self, cfg: Config, net: dict, spec: ObsSpec, resolved: devices.Resolved):
        """resolved: the learner's device, resolved once (learner/placement.py)."""
        self.cfg, self.d = cfg, cfg.dqn
        self.algo = DQN(cfg, net, resolved)
        self.replay = self._replay(spec, resolved)
        ahead = cfg.run.prefetch == "on" or (cfg.run.prefetch == "auto" and resolved.cuda)
        self.batches = Prefetch(self._sample, self.algo.to_device, ahead)
        self._rng_ahead = None  # the replay's random state before the batch prepared ahead was sampled
        self.assembler = Assembler(self.replay, spec)
        self.snapshots = self.d.replay_snapshot  # the replay saved beside each checkpoint
        self.last_losses: dict = {}
        self.anneal_start_frames = -1  # the global frame count when annealing began (thesis 5.4)
        self._learning = None  # unknown until the first call in this process
        self._obs0 = self._updates0 = 0  # the replay ratio counts from here
        self._observations = 0  # as of the last update (prioritized replay's beta)
        self.ranks = 1  # learners in its group (learner/lockstep.py)
        self._round0 = None  # in a group: (observations, updates) when learning started

    def _replay(self, spec: ObsSpec, resolved: devices.Resolved) -> ReplayMemory:
        on_device = self.d.replay_device == "learner"
        if self.d.actor_priorities and not self.d.prioritized:
            raise ConfigError("--dqn.actor_priorities gives prioritized replay its first priorities: "
                              "add --dqn.prioritized true")
        if on_device and self.d.replay_compress != "none":
            raise ConfigError("--dqn.replay_compress packs frames on the host: it does not go with "
                              "--dqn.replay_device learner (pick one)")
        try:
            if on_device:
                return DeviceReplayMemory(self.d.replay_capacity, spec.history, (spec.height, spec.width),
                                          spec.frames_per_step, seed=self.cfg.run.seed, device=resolved.device,
                                          priorities=self._priorities())
            if self.d.replay_compress != "none":
                return CompressedReplayMemory(self.d.replay_capacity, spec.history, (spec.height, spec.width),
                                              spec.frames_per_step, seed=self.cfg.run.seed,
                                              priorities=self._priorities(), codec=self.d.replay_compress)
            return ReplayMemory(self.d.replay_capacity, spec.history, (spec.height, spec.width),
                                spec.frames_per_step, seed=self.cfg.run.seed, priorities=self._priorities())
        except (MemoryError, RuntimeError) as e:  # torch's allocators raise RuntimeErrors (CUDA's: OutOfMemoryError)
            if isinstance(e, RuntimeError) and "alloc" not in str(e).lower() and "out of memory" not in str(e).lower():
                raise
            gib = self.d.replay_capacity * spec.frames_per_step * 1.25 * spec.height * spec.width / 2**30
            where = f"{resolved.device}'s memory" if on_device else "this machine's memory"
            raise ConfigError(f"a replay memory of {self.d.replay_capacity:,} transitions needs about {gib:.1f} GiB "
                              f"of frames, more than {where} can give; lower --dqn.replay_capacity"
                              + (" or keep the frames on the host (--dqn.replay_device host)" if on_device else "")) from None

    def _priorities(self) -> Priorities | None:
        return Priorities(self.d.replay_capacity, self.d.priority_alpha, self.d.priority_eps) if self.d.prioritized else None

    def beta(self, observations: int) -> float:
        """Prioritized replay's importance-weight exponent, annealed to 1 over the run's budget."""
        return linear(self.d.priority_beta, 1.0, self.algo.budget, observations)

    def _sample(self) -> dict:
        return self.replay.sample(self.d.batch_size, self.d.n_step, self.d.gamma, self.beta(self._observations))

    model = property(lambda self: self.algo.online)
    updates = property(lambda self: self.algo.updates)

    def learning(self, at: Progress) -> bool:
        """Training starts after learning_starts observations, and once the replay (empty again
        after a restart without a replay snapshot) holds as many transitions again. The replay
        ratio is counted from the start of this process, or of learning."""
        d = self.d
        now = at.observations >= d.learning_starts and len(self.replay) >= max(1, min(d.learning_starts,
                                                                                      d.replay_capacity))
        if self._learning is None or (now and not self._learning):
            if now and self._learning is not None:
                log.info("training starts at %d observations", at.observations)
            self._obs0, self._updates0 = at.observations, self.algo.updates
            self._learning = now
        return now

    def epsilon(self, at: Progress) -> float:
        if self.anneal_start_frames < 0 and at.observations >= self.d.learning_starts:
            self.anneal_start_frames = at.frames
        start = self.anneal_start_frames
        return self.algo.epsilon(None if start < 0 else at.frames - start)

    def ingest(self, chunk: Chunk, at: Progress) -> Ingested:
        return Ingested(*self.assembler.add(chunk))

    def may_ingest(self, at: Progress, live_actors: int) -> bool:
        ratio = self.d.replay_ratio
        if ratio <= 0:
            return True
        if self.ranks > 1:  # the group's counters and updates, each update a batch of every rank
            if self._round0 is None or len(self.replay) < self._share():
                return True  # (a shard that cannot give batches yet fills)
            (obs0, updates0), slack = self._round0, self.cfg.run.chunk_steps * max(1, live_actors) * self.ranks
        elif not self.learning(at):
            return True
        else:
            obs0, updates0, slack = self._obs0, self._updates0, self.cfg.run.chunk_steps * max(1, live_actors)
        # Ahead on data by more than a chunk per actor: stop reading; without credits the
        # actors wait for the learner.
        return at.observations - obs0 <= self.ranks * (self.algo.updates - updates0) / ratio + slack

    def train(self, at: Progress) -> bool:
        """One update if one is due; returns whether it trained."""
        ratio = self.d.replay_ratio
        if not self.learning(at):
            return False
        if ratio > 0 and self.algo.updates - self._updates0 >= ratio * (at.observations - self._obs0):
            return False
        return self._update(at)

    # -- in a learner group (learner/lockstep.py): every rank calls these at the same turns ----
    def grouped(self, group) -> None:
        self.algo.group, self.ranks = group, group.size

    def wants_update(self, at: Progress) -> bool:
        """This rank's vote for the group's update: once its shard holds its share of
        learning_starts, whether an update is due by the group's counters and updates (each a
        batch of every rank: the replay ratio counts them so). The pace counts from the
        group's first update in this process, as a single learner's counts from its start."""
        if at.observations < self.d.learning_starts or len(self.replay) < self._share():
            return False
        if self._round0 is None or self.d.replay_ratio <= 0:
            return True
        obs0, updates0 = self._round0
        return self.ranks * (self.algo.updates - updates0) < self.d.replay_ratio * (at.observations - obs0)

    def align(self) -> float:
        return self.algo.group.align(self.algo.tensors())

    def group_round(self, at: Progress) -> bool:
        """This rank's part of the group's update: a batch of its shard, or an idle step while
        the shard holds fewer than its share of learning_starts (a restart without a replay
        snapshot empties it: it fills again meanwhile, unpaced)."""
        before = self.algo.updates
        if len(self.replay) >= self._share():
            self._update(at)
        else:
            self._observations = at.observations
            self.algo.idle_step(at.observations)
        stepped = self.algo.updates > before
        if stepped and self._round0 is None:  # the same turn on every rank
            self._round0 = (at.observations, before)
            log.info("training starts at %d observations of the group", at.observations)
        return stepped

    def _share(self) -> int:
        """What a shard holds before it gives batches: its share of learning_starts."""
        return max(1, min(self.d.learning_starts // self.ranks, self.d.replay_capacity))

    def _update(self, at: Progress) -> bool:
        self._observations = at.observations
        batch = self.batches.take()
        drawn = batch.pop("indices", None)
        self.last_losses = self.algo.step(batch, at.observations)
        if drawn is not None:
            self.replay.update_priorities(drawn.cpu().numpy(), self.algo.td_errors.float().cpu().numpy())
        if self.batches.ahead:  # the device runs the update meanwhile
            self._rng_ahead = self.replay.rng.bit_generator.state
            self.batches.prepare()
        return True

    def metrics(self) -> dict:
        return {"replay/size": len(self.replay), "replay/capacity": self.replay.capacity,
                "replay/frames_mb": self.replay.frame_bytes() / 2**20,
                "replay/valid": self.replay.valid_count(), "device/host_to_device_mb": self.algo.to_device.bytes / 2**20,
                **({"replay/priority_beta": self.beta(self._observations),
                    "replay/priorities_refused": self.replay.priorities.refused,
                    "replay/priorities_from_actors": self.replay.priorities.from_actors} if self.d.prioritized else {}),
                **{k: float(v) for k, v in self.last_losses.items()}}

    def replay_arrays(self, streamed: bool = False) -> dict:
        return self.replay.snapshot(streamed)

    def restore_replay(self, arrays: dict) -> int:
        self.replay.restore(arrays)
        self.batches.drop()  # sampled from the memory before it was restored
        return len(self.replay)

    def state_dict(self) -> dict:
        """The replay's random state is the one before a batch prepared ahead was sampled: a
        resumed learner samples that batch again (from the replay as the checkpoint has it), as
        one without prefetching would."""
        rng = self._rng_ahead if self.batches.pending else self.replay.rng.bit_generator.state
        return {**self.algo.state_dict(), "replay_rng": json.dumps(rng), "anneal_start_frames": self.anneal_start_frames}

    def load_state_dict(self, state: dict) -> None:
        self.algo.load_state_dict(state)
        self.batches.drop()
        self.replay.rng.bit_generator.state = json.loads(state["replay_rng"])
        self.anneal_start_frames = int(state["anneal_start_frames"])
