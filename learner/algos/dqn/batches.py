"""The batches DQN's updates take from the replay memory: sampled at the run's batch size,
n-step and gamma, with prioritized replay's importance-weight exponent beta annealed from
--dqn.priority_beta to 1 over the run's budget, by the observations as of the last update; and
one batch prepared ahead while the update runs on the device (--run.prefetch, feed.Prefetch).

It owns what prefetching adds: the batch prepared ahead and the replay's random state from
before it was sampled, the state a checkpoint keeps (`rng_state`), so that a resumed learner
samples that batch again, from the replay as the checkpoint has it, as one without prefetching
would.
"""
from __future__ import annotations

from common.schedules import linear
from learner.algos.dqn.config import DQNConfig
from learner.algos.dqn.replay import ReplayMemory
from learner.algos.feed import Prefetch, ToDevice


class Batches:
    def __init__(self, replay: ReplayMemory, d: DQNConfig, budget: int, to_device: ToDevice, ahead: bool):
        """budget: the run's observations (beta reaches 1 there); ahead: prefetch."""
        self.replay, self.d, self.budget = replay, d, budget
        self.feed = Prefetch(self._sample, to_device, ahead)
        self.observations = 0  # as of the last update (prioritized replay's beta)
        self._rng_ahead = None  # the replay's random state before the batch prepared ahead was sampled

    ahead = property(lambda self: self.feed.ahead)  # whether a batch is prepared ahead
    pending = property(lambda self: self.feed.pending)  # one is prepared now

    def beta(self, observations: int) -> float:
        """Prioritized replay's importance-weight exponent, annealed to 1 over the run's budget."""
        return linear(self.d.priority_beta, 1.0, self.budget, observations)

    def _sample(self) -> dict:
        return self.replay.sample(self.d.batch_size, self.d.n_step, self.d.gamma, self.beta(self.observations))

    def take(self, observations: int) -> dict:
        """The batch for the update at `observations` (on the device)."""
        self.observations = observations
        return self.feed.take()

    def prepare(self) -> None:
        """After an update was launched: the next batch, prepared ahead (when it is)."""
        if self.feed.ahead:  # the device runs the update meanwhile
            self._rng_ahead = self.replay.rng.bit_generator.state
            self.feed.prepare()

    def drop(self) -> None:
        """Forget the batch prepared ahead (sampled from a memory since restored)."""
        self.feed.drop()

    def rng_state(self) -> dict:
        """The replay's random state as of before the batch prepared ahead, if one is."""
        return self._rng_ahead if self.feed.pending else self.replay.rng.bit_generator.state

    def load_rng_state(self, state: dict) -> None:
        self.feed.drop()
        self.replay.rng.bit_generator.state = state
