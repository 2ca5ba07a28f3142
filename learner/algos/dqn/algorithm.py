"""DQN's record in the registry (learner/algos/registry.py): what the learner needs of it."""
from __future__ import annotations

from common.config import Config
from learner.algos.base import Algorithm, trunk
from learner.algos.dqn import plugin
from learner.algos.dqn.acting import QActing
from learner.algos.dqn.config import DQNConfig
from learner.algos.dqn.trainer import EPOCH_OBSERVATIONS, EVAL_OBSERVATIONS, DQNTrainer, describe
from learner.gate import ArrayCheck
from protos.experience import ObsSpec

PRIORITIES = ArrayCheck(low=0.0, means=">= 0 (priorities)")


def network(cfg: Config, spec: ObsSpec) -> tuple:
    return describe(trunk(cfg, spec), cfg.dqn), spec


def arrays(cfg: Config) -> dict:
    """Ape-X's first priorities from the actors, when asked (--dqn.actor_priorities)."""
    return {"priorities": PRIORITIES} if cfg.dqn.actor_priorities else {}


def settings(cfg: Config) -> dict:
    """The discount of the priorities actors compute (settings.priority_gamma)."""
    return {"priority_gamma": cfg.dqn.gamma}


def progress(row: dict) -> list:
    if "charts/replay_size" not in row:
        return []
    return [f"replay {row['charts/replay_size']:,}/{row['charts/replay_capacity']:,}", f"eps {row['charts/epsilon']:.3f}"]


ALGORITHM = Algorithm("dqn", network, DQNTrainer, "online", EPOCH_OBSERVATIONS, EVAL_OBSERVATIONS,
                      lambda cfg: cfg.run.chunk_steps, arrays=arrays, eval_epsilon=QActing.eval_epsilon,
                      config=(plugin.SECTION, DQNConfig), settings=settings, progress=progress)
