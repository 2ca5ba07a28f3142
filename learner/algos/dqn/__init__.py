"""DQN (thesis 4.1, 5.3, 5.4): losses.py (TD targets and the loss), replay.py (the replay
memory, each frame stored once), assembler.py (admitted chunks become replay transitions),
trainer.py (the update step and the trainer: replay ratio, epsilon schedule). ALGORITHM is its
record in the registry."""
from __future__ import annotations

from common.config import Config
from learner.algos.base import Algorithm, trunk
from learner.algos.dqn.trainer import EPOCH_OBSERVATIONS, EVAL_OBSERVATIONS, DQNTrainer, describe
from protos.experience import ObsSpec


def network(cfg: Config, spec: ObsSpec) -> tuple:
    return describe(trunk(cfg, spec), cfg.dqn), spec


def arrays(cfg: Config) -> tuple:
    """Ape-X's first priorities from the actors, when asked (--dqn.actor_priorities)."""
    return ("priorities",) if cfg.dqn.actor_priorities else ()


ALGORITHM = Algorithm("dqn", network, DQNTrainer, "online", EPOCH_OBSERVATIONS, EVAL_OBSERVATIONS,
                      lambda cfg: cfg.run.chunk_steps, arrays=arrays, eval_epsilon=lambda cfg: cfg.dqn.eval_epsilon)
