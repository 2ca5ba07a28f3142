"""The algorithms, one record each: the one place that knows them by name.

A record says what the rest of the system needs of an algorithm: the network actors act with
(its description, whose head fixes the acting rule, common/acting.py), the trainer the learner
service drives (learner/trainer.py), which of the trainer's state dicts holds the acting
network in a checkpoint, the thesis's epoch and evaluation sizes, the agent steps per
experience message, and how many games `doomfleet train` plays.

Adding an algorithm: its hyperparameters as a section of common/config.py (and its name among
`--run.algo`'s choices), one module with its trainer, and one entry in ALGORITHMS.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Callable

from common.config import Config, ConfigError
from learner import a3c, dqn
from learner.gate import BASE_ARRAYS, Rules
from learner.trainer import Trainer, budget
from protos.experience import ObsSpec
from protos.settings import ActorSettings


@dataclass(frozen=True)
class Algorithm:
    name: str
    network: Callable[[Config, ObsSpec], tuple]  # -> (network description, experience spec)
    trainer: Callable[[Config, dict, ObsSpec], Trainer] | None  # None: nothing trains
    policy_key: str | None  # the trainer state dict that holds the acting network
    epoch_observations: int  # thesis 5.4
    eval_observations: int  # thesis 5.4
    steps_per_message: Callable[[Config], int]
    games: int | None = None  # games `doomfleet train` plays at once, --run.games_per_actor to a process; None: a process per core
    arrays: tuple = ()  # what a chunk carries beyond frames, actions, rewards and raw_rewards (settings.arrays)

    @property
    def trains(self) -> bool:
        return self.trainer is not None

    def rules(self, cfg: Config, spec: ObsSpec) -> Rules:
        """What the gate admits for this algorithm (learner/gate.py)."""
        return Rules(spec, BASE_ARRAYS + self.arrays, cfg.run.games_per_actor, self.steps_per_message(cfg),
                     cfg.env.action_repeat)


def actor_settings(cfg: Config, algorithm: Algorithm) -> ActorSettings:
    """What an actor needs to play and stream (a welcome's `settings`), and nothing else."""
    return ActorSettings(env=dataclasses.asdict(cfg.env), steps_per_message=algorithm.steps_per_message(cfg),
                         send_window=cfg.run.send_window, seed=cfg.run.seed, game_timeout_s=cfg.run.game_timeout_s,
                         games=cfg.run.games_per_actor, arrays=BASE_ARRAYS + algorithm.arrays)


def trunk(cfg: Config, spec: ObsSpec) -> dict:
    """The description of the convolutional trunk over the run's observations (thesis 4.1)."""
    return {"arch": cfg.net.arch, "history": spec.history, "height": spec.height, "width": spec.width,
            "n_actions": spec.n_actions}


def _q_network(cfg: Config, spec: ObsSpec) -> tuple:
    return dqn.describe(trunk(cfg, spec), cfg.dqn), spec


def _uniform(cfg: Config, spec: ObsSpec) -> tuple:
    return {**trunk(cfg, spec), "head": "q"}, spec  # never given weights: it plays uniformly


def _lstm_network(cfg: Config, spec: ObsSpec) -> tuple:
    # rollouts carry the LSTM state at their start, of this size
    return a3c.describe(trunk(cfg, spec), cfg.a3c), dataclasses.replace(spec, lstm_layers=1,
                                                                         lstm_size=cfg.a3c.lstm_size)


ALGORITHMS = {
    "dqn": Algorithm("dqn", _q_network, dqn.DQNTrainer, "online", dqn.EPOCH_OBSERVATIONS, dqn.EVAL_OBSERVATIONS,
                     lambda cfg: cfg.run.chunk_steps),
    "a3c": Algorithm("a3c", _lstm_network, a3c.A3CTrainer, "model", a3c.EPOCH_OBSERVATIONS, a3c.EVAL_OBSERVATIONS,
                     lambda cfg: cfg.a3c.rollout_steps, games=16, arrays=("behaviour_logp", "lstm_h", "lstm_c")),  # thesis 5.4: "16 learning threads", each its own game
    # the uniform random policy, evaluated like a learned one each epoch: a baseline
    "random": Algorithm("random", _uniform, None, None, dqn.EPOCH_OBSERVATIONS, dqn.EVAL_OBSERVATIONS,
                        lambda cfg: cfg.run.chunk_steps),
}


def get(name: str) -> Algorithm:
    try:
        return ALGORITHMS[name]
    except KeyError:
        raise ConfigError(f"unknown algorithm {name!r}; known: {', '.join(ALGORITHMS)}") from None


def of(cfg: Config) -> Algorithm:
    return get(cfg.run.algo)


def epoch_size(cfg: Config) -> int:
    return cfg.run.epoch_observations or of(cfg).epoch_observations


def eval_size(cfg: Config) -> int:
    return cfg.run.eval_observations or of(cfg).eval_observations


def run_budget(cfg: Config) -> int:
    return budget(cfg.run, of(cfg).epoch_observations)
