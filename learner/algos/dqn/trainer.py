"""DQN (thesis 4.1, 5.3, 5.4): the trainer the learner service drives. It composes parts that
each keep their own state: the update step (update.py: the networks, the optimizer, one
update), the replay memory (replay.py, built as the settings ask by replay_setup.py), the
batches updates take from it (batches.py: n-step, beta, one prepared ahead), when training
starts and the replay ratio's pace (pace.py, a learner group's included) and the epsilon
schedule (exploration.py). The trainer keeps what an update does with them (its TD errors
become priorities), the metrics and the checkpoint's state. The losses are in losses.py."""
from __future__ import annotations

import json

from common import devices
from common.config import Config
from learner.algos.base import Ingested, Progress
from learner.algos.dqn.assembler import Assembler
from learner.algos.dqn.batches import Batches
from learner.algos.dqn.exploration import Exploration
from learner.algos.dqn.pace import Pace
from learner.algos.dqn.replay_setup import build_replay
from learner.algos.dqn.update import EPOCH_OBSERVATIONS, EVAL_OBSERVATIONS, DQN, describe  # noqa: F401 - also read from here
from learner.gate import Chunk
from protos.experience import ObsSpec


class DQNTrainer:
    """Chunks become replay transitions; updates sample the replay at the replay ratio, and
    exploration follows one epsilon schedule driven by the global frame count."""

    def __init__(self, cfg: Config, net: dict, spec: ObsSpec, resolved: devices.Resolved):
        """resolved: the learner's device, resolved once (learner/placement.py)."""
        self.cfg, self.d = cfg, cfg.dqn
        self.algo = DQN(cfg, net, resolved)
        self.replay = build_replay(self.d, spec, cfg.run.seed, resolved)
        ahead = cfg.run.prefetch == "on" or (cfg.run.prefetch == "auto" and resolved.cuda)
        self.batches = Batches(self.replay, self.d, self.algo.budget, self.algo.to_device, ahead)
        self.assembler = Assembler(self.replay, spec)
        self.snapshots = self.d.replay_snapshot  # the replay saved beside each checkpoint
        self.last_losses: dict = {}
        self.exploration = Exploration(self.d.learning_starts, self.algo.epsilon)
        self.pace = Pace(self.d, cfg.run.chunk_steps, lambda: len(self.replay), lambda: self.algo.updates)

    model = property(lambda self: self.algo.online)
    updates = property(lambda self: self.algo.updates)
    ranks = property(lambda self: self.pace.ranks)  # learners in its group (learner/lockstep.py)
    anneal_start_frames = property(lambda self: self.exploration.anneal_start_frames,  # (thesis 5.4)
                                   lambda self, frames: setattr(self.exploration, "anneal_start_frames", frames))

    def beta(self, observations: int) -> float:
        """Prioritized replay's importance-weight exponent, annealed to 1 over the run's budget."""
        return self.batches.beta(observations)

    def learning(self, at: Progress) -> bool:
        return self.pace.learning(at)

    def epsilon(self, at: Progress) -> float:
        return self.exploration.epsilon(at)

    def ingest(self, chunk: Chunk, at: Progress) -> Ingested:
        return Ingested(*self.assembler.add(chunk))

    def may_ingest(self, at: Progress, live_actors: int) -> bool:
        return self.pace.may_ingest(at, live_actors)

    def train(self, at: Progress) -> bool:
        """One update if one is due; returns whether it trained."""
        return self.pace.due(at) and self._update(at)

    # -- in a learner group (learner/lockstep.py): every rank calls these at the same turns ----
    def grouped(self, group) -> None:
        self.algo.group, self.pace.ranks = group, group.size

    def wants_update(self, at: Progress) -> bool:
        """This rank's vote for the group's update (pace.py)."""
        return self.pace.wants_update(at)

    def align(self) -> float:
        return self.algo.group.align(self.algo.tensors())

    def group_round(self, at: Progress) -> bool:
        """This rank's part of the group's update: a batch of its shard, or an idle step while
        the shard holds fewer than its share of learning_starts (a restart without a replay
        snapshot empties it: it fills again meanwhile, unpaced)."""
        before = self.algo.updates
        if len(self.replay) >= self.pace.share():
            self._update(at)
        else:
            self.batches.observations = at.observations
            self.algo.idle_step(at.observations)
        stepped = self.algo.updates > before
        if stepped:
            self.pace.stepped(at, before)
        return stepped

    def _update(self, at: Progress) -> bool:
        batch = self.batches.take(at.observations)
        drawn = batch.pop("indices", None)
        self.last_losses = self.algo.step(batch, at.observations)
        if drawn is not None:
            self.replay.update_priorities(drawn.cpu().numpy(), self.algo.td_errors.float().cpu().numpy())
        self.batches.prepare()
        return True

    def metrics(self) -> dict:
        return {"replay/size": len(self.replay), "replay/capacity": self.replay.capacity,
                "replay/frames_mb": self.replay.frame_bytes() / 2**20,
                "replay/valid": self.replay.valid_count(), "device/host_to_device_mb": self.algo.to_device.bytes / 2**20,
                **({"replay/priority_beta": self.beta(self.batches.observations),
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
        """The replay's random state is the one before a batch prepared ahead was sampled
        (batches.py): a resumed learner samples that batch again."""
        return {**self.algo.state_dict(), "replay_rng": json.dumps(self.batches.rng_state()),
                "anneal_start_frames": self.anneal_start_frames}

    def load_state_dict(self, state: dict) -> None:
        self.algo.load_state_dict(state)
        self.batches.load_rng_state(json.loads(state["replay_rng"]))
        self.anneal_start_frames = int(state["anneal_start_frames"])
