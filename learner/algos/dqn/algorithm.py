"""DQN's record in the registry (learner/algos/registry.py): what the learner needs of it."""
from __future__ import annotations

from common.config import Config
from common.metric_names import Metric
from learner.algos.base import Algorithm, trunk
from learner.algos.feed import HOST_TO_DEVICE
from learner.algos.optim import LEARNING_RATE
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
    if "replay/size" not in row:
        return []
    return [f"replay {row['replay/size']:,}/{row['replay/capacity']:,}", f"eps {row['charts/epsilon']:.3f}"]


METRICS = (
    Metric("replay/size", "transitions in the replay memory", old=("charts/replay_size",)),
    Metric("replay/capacity", "the replay memory's size in transitions (--dqn.replay_capacity)",
           old=("charts/replay_capacity",)),
    Metric("replay/valid", "transitions whose frames are all still in the frame ring, so they can be sampled",
           old=("charts/replay_valid",)),
    Metric("replay/frames_mb", "MiB the frame ring takes: its whole size uncompressed, the packed blocks written so "
           "far with --dqn.replay_compress", old=("charts/replay_frames_mb",)),
    Metric("replay/priority_beta", "prioritized replay's importance-weight exponent now (--dqn.priority_beta, "
           "annealed to 1 over the run; with --dqn.prioritized)", old=("charts/priority_beta",)),
    Metric("replay/priorities_refused", "batches of TD errors not taken as priorities (NaN or infinite: a diverged "
           "update); the sum tree kept what it had", "counter", old=("charts/priorities_refused",)),
    Metric("replay/priorities_from_actors", "transitions that came in at the priority their actor computed "
           "(--dqn.actor_priorities), since the learner started", "counter", old=("charts/priorities_from_actors",)),
    Metric("losses/td_loss", "the newest update's TD loss (--dqn.loss: squared error or Huber)"),
    Metric("losses/q_values", "the mean Q-value over the newest update's batch, every action's"),
    LEARNING_RATE,
    HOST_TO_DEVICE,
)


ALGORITHM = Algorithm("dqn", network, DQNTrainer, "online", EPOCH_OBSERVATIONS, EVAL_OBSERVATIONS,
                      lambda cfg: cfg.run.chunk_steps, arrays=arrays, eval_epsilon=QActing.eval_epsilon,
                      config=(plugin.SECTION, DQNConfig), settings=settings, progress=progress, metrics=METRICS)
