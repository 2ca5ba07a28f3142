"""What the learner service does with experience, per algorithm.

DQNTrainer: chunks become replay transitions; updates sample the replay at the replay ratio,
and exploration follows one epsilon schedule driven by the global frame count.
A3CTrainer: each chunk is a rollout, applied as one update when it arrives (A3C-style), unless
its policy lag is over the limit.
Both keep the service's counters in `c` (frames, observations, version, ...) up to date only
through the service; they read them here.
"""
from __future__ import annotations

import json

from common.config import Config, ConfigError
from learner.a3c import A3C
from learner.dqn import DQN
from learner.ingest import Assembler
from learner.replay import ReplayMemory
from learner.rollouts import RolloutAssembler
from protos import Message
from protos.experience import ObsSpec


class DQNTrainer:
    def __init__(self, cfg: Config, net: dict, spec: ObsSpec):
        self.cfg = cfg
        self.algo = DQN(cfg, net)
        try:
            self.replay = ReplayMemory(cfg.dqn.replay_capacity, spec.history, (spec.height, spec.width),
                                       spec.frames_per_step, seed=cfg.run.seed)
        except MemoryError:
            gib = cfg.dqn.replay_capacity * spec.frames_per_step * 1.25 * spec.height * spec.width / 2**30
            raise ConfigError(f"a replay memory of {cfg.dqn.replay_capacity:,} transitions needs about {gib:.1f} GiB "
                              f"of frames, more than this machine can give; lower --dqn.replay_capacity") from None
        self.assembler = Assembler(self.replay, spec)
        self.epsilon = self.algo.epsilon(None)
        self.last_losses: dict = {}
        self._obs0 = self._updates0 = 0

    model = property(lambda self: self.algo.online)
    updates = property(lambda self: self.algo.updates)
    episodes = property(lambda self: self.assembler.episodes)

    def learning(self, c: dict) -> bool:
        """Training starts after learning_starts observations, and once the replay (empty again
        after a restart without a replay snapshot) holds as many transitions again."""
        d = self.cfg.dqn
        return c["observations"] >= d.learning_starts and len(self.replay) >= max(1, min(d.learning_starts, d.replay_capacity))

    def begin(self, c: dict) -> None:
        """Count the replay ratio from here (the start of this process, or of learning)."""
        self._obs0, self._updates0 = c["observations"], self.algo.updates

    def update_schedules(self, c: dict) -> None:
        if c["anneal_start_frames"] < 0 and c["observations"] >= self.cfg.dqn.learning_starts:
            c["anneal_start_frames"] = c["frames"]
        start = c["anneal_start_frames"]
        self.epsilon = self.algo.epsilon(None if start < 0 else c["frames"] - start)

    def ingest(self, msg: Message, c: dict) -> int:
        return self.assembler.add(msg)

    def may_ingest(self, c: dict, live_actors: int) -> bool:
        ratio = self.cfg.dqn.replay_ratio
        if ratio <= 0 or not self.learning(c):
            return True
        # Ahead on data by more than a chunk per actor: stop reading; without credits the
        # actors wait for the learner.
        slack = self.cfg.steps_per_chunk() * max(1, live_actors)
        return c["observations"] - self._obs0 <= (self.algo.updates - self._updates0) / ratio + slack

    def train(self, c: dict) -> bool:
        """One update if one is due; returns whether it trained."""
        ratio = self.cfg.dqn.replay_ratio
        if not self.learning(c):
            return False
        if ratio > 0 and self.algo.updates - self._updates0 >= ratio * (c["observations"] - self._obs0):
            return False
        self.last_losses = self.algo.update(self.replay.sample(self.cfg.dqn.batch_size), c["observations"])
        return True

    def metrics(self) -> dict:
        return {"charts/replay_size": len(self.replay), "charts/replay_capacity": self.replay.capacity,
                "charts/replay_valid": self.replay.valid_count(), **self.last_losses}

    def state_dict(self) -> dict:
        return {**self.algo.state_dict(), "replay_rng": json.dumps(self.replay.rng.bit_generator.state)}

    def load_state_dict(self, state: dict) -> None:
        self.algo.load_state_dict(state)
        self.replay.rng.bit_generator.state = json.loads(state["replay_rng"])


class A3CTrainer:
    epsilon = 0.0  # A3C explores by sampling its policy (and its entropy bonus)

    def __init__(self, cfg: Config, net: dict, spec: ObsSpec):
        self.cfg = cfg
        self.algo = A3C(cfg.a3c, net, cfg.run.budget(), cfg.run.seed)
        self.assembler = RolloutAssembler(spec)
        self.last_losses: dict = {}
        self.stale = 0  # rollouts dropped for policy lag
        self.pending: list = []  # fresh rollouts waiting for a batch of --a3c.batch_rollouts

    model = property(lambda self: self.algo.model)
    updates = property(lambda self: self.algo.updates)
    episodes = property(lambda self: self.assembler.episodes)

    def learning(self, c: dict) -> bool:
        return True

    def begin(self, c: dict) -> None:
        pass

    def update_schedules(self, c: dict) -> None:
        pass

    def ingest(self, msg: Message, c: dict) -> int:
        """Assemble the rollout and apply it (with --a3c.batch_rollouts, once that many are
        waiting); a rollout too old is dropped but still counts as collected."""
        rollout = self.assembler.add(msg)
        if not self.algo.fresh_enough(rollout, c["version"]):
            self.stale += 1
        else:
            self.pending.append(rollout)
            if len(self.pending) >= self.cfg.a3c.batch_rollouts:
                self.last_losses = self.algo.update(self.pending, c["observations"])
                self.pending = []
        return len(rollout.actions)

    def may_ingest(self, c: dict, live_actors: int) -> bool:
        return True

    def train(self, c: dict) -> bool:
        return False  # updates happen as rollouts arrive

    def metrics(self) -> dict:
        return {"charts/rollouts_dropped_for_lag": self.stale, **self.last_losses}

    def state_dict(self) -> dict:
        return self.algo.state_dict()

    def load_state_dict(self, state: dict) -> None:
        self.algo.load_state_dict(state)


def make_trainer(cfg: Config, net: dict, spec: ObsSpec):
    return {"dqn": DQNTrainer, "a3c": A3CTrainer}[cfg.run.algo](cfg, net, spec)

