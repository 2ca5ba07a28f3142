"""The algorithms by name: the one place that lists them.

Each algorithm is a folder of this wing whose package holds its record (`ALGORITHM`, a
learner.algos.base.Algorithm) and one entry below. Adding one: its folder (losses, assembler,
trainer; the roles of base.py), its entry here (or `register` from code that runs before the
learner starts, as a test or a plugin does), and its hyperparameters as a config section
(`Algorithm.config`, or a section of common/config.py). Nothing else knows algorithms by name.
"""
from __future__ import annotations

import dataclasses

from common.config import Config, ConfigError, add_section, remove_section
from learner.algos import a3c, dqn
from learner.algos.base import Algorithm, budget, trunk
from protos.settings import ActorSettings


def _uniform(cfg: Config, spec) -> tuple:
    return {**trunk(cfg, spec), "head": "q"}, spec  # never given weights: it plays uniformly


# the uniform random policy, evaluated like a learned one each epoch: a baseline
RANDOM = Algorithm("random", _uniform, None, None, dqn.EPOCH_OBSERVATIONS, dqn.EVAL_OBSERVATIONS,
                   lambda cfg: cfg.run.chunk_steps)

ALGORITHMS = {a.name: a for a in (dqn.ALGORITHM, a3c.ALGORITHM, RANDOM)}


def register(algorithm: Algorithm) -> None:
    """Add an algorithm (and its config section) to the registry, for `--run.algo NAME`."""
    if algorithm.name in ALGORITHMS and ALGORITHMS[algorithm.name] is not algorithm:
        raise ValueError(f"an algorithm named {algorithm.name!r} is registered already")
    if algorithm.config is not None:
        add_section(*algorithm.config)
    ALGORITHMS[algorithm.name] = algorithm


def unregister(name: str) -> None:
    """Remove a registered algorithm and its config section (a test's or a plugin's)."""
    algorithm = ALGORITHMS.pop(name)
    if algorithm.config is not None:
        remove_section(algorithm.config[0])


def get(name: str) -> Algorithm:
    try:
        return ALGORITHMS[name]
    except KeyError:
        raise ConfigError(f"unknown algorithm {name!r} (--run.algo); known: {', '.join(ALGORITHMS)}") from None


def of(cfg: Config) -> Algorithm:
    return get(cfg.run.algo)


def epoch_size(cfg: Config) -> int:
    return cfg.run.epoch_observations or of(cfg).epoch_observations


def eval_size(cfg: Config) -> int:
    return cfg.run.eval_observations or of(cfg).eval_observations


def run_budget(cfg: Config) -> int:
    return budget(cfg.run, of(cfg).epoch_observations)


def actor_settings(cfg: Config, algorithm: Algorithm) -> ActorSettings:
    """What an actor needs to play and stream (a welcome's `settings`), and nothing else."""
    return ActorSettings(env=dataclasses.asdict(cfg.env), steps_per_message=algorithm.steps_per_message(cfg),
                         send_window=cfg.run.send_window, seed=cfg.run.seed, game_timeout_s=cfg.run.game_timeout_s,
                         games=cfg.run.games_per_actor, arrays=algorithm.chunk_arrays(cfg),
                         priority_gamma=cfg.dqn.gamma)
