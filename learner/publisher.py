"""The weights, out: each new version is broadcast to the actors (PUB) and handed to the hooks
beside the loop (the policy service; learner/hooks.py). A version is published only when the
weights changed since the last one, and the loop asks at most every --run.publish_interval_s.

The exploration rate goes out with them: a trainer that explores on a schedule (DQN's epsilon,
learner/algos/base.py's `Explores`) sets it from the run's progress; the actors' status replies
and every broadcast carry it.
"""
from __future__ import annotations

from typing import Callable

from common.networks import to_arrays
from learner.algos.base import Explores, Progress, Trainer
from learner.wire import Wire


class Exploration:
    def __init__(self, trainer: Trainer, progress: Callable[[], Progress]):
        self.schedule = trainer if isinstance(trainer, Explores) else None
        self.progress = progress
        self.epsilon = 0.0
        self.update()

    def update(self) -> float:
        if self.schedule is not None:
            self.epsilon = self.schedule.epsilon(self.progress())
        return self.epsilon


class Publisher:
    def __init__(self, wire: Wire, trainer: Trainer, next_version: Callable[[int], int], identity: dict,
                 hooks: tuple = ()):
        """next_version(updates) -> the version of a new broadcast (learner/run/runstate.py);
        identity: what every broadcast says of the network (algo, net)."""
        self.wire, self.trainer, self.next_version = wire, trainer, next_version
        self.identity, self.hooks = dict(identity), tuple(hooks)
        self.published_updates = -1  # the trainer's updates at the last broadcast

    def changed(self) -> bool:
        return self.trainer.updates != self.published_updates

    def publish(self, epsilon: float, frames: int) -> int:
        """Broadcast the weights under a new version and hand them to the hooks; returns the version."""
        version = self.next_version(self.trainer.updates)
        meta = {"version": version, "epsilon": epsilon, "global_frames": frames, **self.identity}
        self.wire.publish(meta, to_arrays(self.trainer.model))
        self.published_updates = self.trainer.updates
        for hook in self.hooks:
            hook.on_weights(version, self.trainer.model)
        return version
