"""The algorithms by name: the one place that lists them for the learner.

Each algorithm is a folder of this wing holding all that is its own (docs/architecture.md,
"Adding an algorithm"): what every process of its runs needs, registered by its `plugin.py`
(its config section, its heads and their acting rules), and its record for the learner, its
`algorithm.py`'s ALGORITHM (a learner.algos.base.Algorithm). The built-in ones are listed
below; any other registers its record with `register` from a plugin (common/plugins.py) or a
test, and `get` finds it once this process's plugins are loaded.
"""
from __future__ import annotations

from common import plugins
from common.config import Config, ConfigError, register_section, unregister_section, values_of
from learner.algos import baseline
from learner.algos.base import Algorithm, budget
from learner.algos.dqn.algorithm import ALGORITHM as DQN  # isort: skip - DQN's section first, as in --help ever since
from learner.algos.a3c.algorithm import ALGORITHM as A3C  # isort: skip
from protos.settings import ActorSettings

ALGORITHMS = {a.name: a for a in (DQN, A3C, baseline.ALGORITHM)}


def register(algorithm: Algorithm) -> None:
    """Add an algorithm (and its config section, if its record names one) to the registry, for
    `--run.algo NAME`."""
    if algorithm.name in ALGORITHMS and ALGORITHMS[algorithm.name] is not algorithm:
        raise ValueError(f"an algorithm named {algorithm.name!r} is registered already")
    if algorithm.config is not None:
        register_section(*algorithm.config)
    ALGORITHMS[algorithm.name] = algorithm


def unregister(name: str) -> None:
    """Remove a registered algorithm and its config section (a test's or a plugin's)."""
    algorithm = ALGORITHMS.pop(name)
    if algorithm.config is not None:
        unregister_section(algorithm.config[0])


def get(name: str) -> Algorithm:
    if name not in ALGORITHMS:
        plugins.load()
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
    """What an actor needs to play and stream (a welcome's `settings`), and nothing else: the
    run's, and the fields the algorithm sets (Algorithm.settings)."""
    return ActorSettings(env=values_of(cfg.env), steps_per_message=algorithm.steps_per_message(cfg),
                         send_window=cfg.run.send_window, seed=cfg.run.seed, game_timeout_s=cfg.run.game_timeout_s,
                         games=cfg.run.games_per_actor, arrays=algorithm.chunk_arrays(cfg), **algorithm.settings(cfg))
