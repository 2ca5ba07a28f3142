"""LSTM-A3C's record in the registry (learner/algos/registry.py): what the learner needs of it."""
from __future__ import annotations

import dataclasses

from common.config import Config
from common.metric_names import Metric
from learner.algos.a3c import plugin
from learner.algos.a3c.config import A3CConfig
from learner.algos.a3c.trainer import EPOCH_OBSERVATIONS, EVAL_OBSERVATIONS, A3CTrainer, describe
from learner.algos.base import Algorithm, trunk
from learner.algos.feed import HOST_TO_DEVICE
from learner.algos.optim import LEARNING_RATE
from learner.gate import LOG_PROBABILITIES, ArrayCheck
from protos.experience import ObsSpec

# a rollout carries the behaviour log-probabilities of its actions and the LSTM state before
# its first step, of the network's size
LSTM_STATE = ArrayCheck(shape=lambda spec: (spec.lstm_layers, spec.lstm_size))
ARRAYS = {"behaviour_logp": LOG_PROBABILITIES, "lstm_h": LSTM_STATE, "lstm_c": LSTM_STATE}


def network(cfg: Config, spec: ObsSpec) -> tuple:
    # rollouts carry the LSTM state at their start, of this size
    return describe(trunk(cfg, spec), cfg.a3c), dataclasses.replace(spec, lstm_layers=1, lstm_size=cfg.a3c.lstm_size)


def progress(row: dict) -> list:
    if "losses/entropy" not in row:
        return []
    return [f"entropy {row['losses/entropy']:.3f}", f"value loss {row['losses/value_loss']:.4f}"]


METRICS = (
    Metric("losses/policy_loss", "the newest update's policy-gradient loss"),
    Metric("losses/value_loss", "the newest update's critic loss"),
    Metric("losses/entropy", "the policy's mean entropy over the newest update (ln of the number of actions for a "
           "uniform policy)"),
    LEARNING_RATE,
    Metric("offpolicy/log_ratio_abs", "over the newest update's actions, the mean of the absolute log pi/mu: how far "
           "the learner's policy is from the one the actors acted with (about 0 when the learner recomputes what the "
           "actors computed and the weights have not moved since; 1 for an action the actor thought e times less "
           "likely)"),
    Metric("offpolicy/log_ratio_max", "the largest of the same"),
    Metric("losses/clip_fraction", "with --a3c.clip, the share of the newest update's steps whose ratio of the "
           "learner's policy to the actors' was outside the clip (its last pass): how much the clip held back"),
    Metric("experience/rollouts_dropped_for_lag", "rollouts dropped for being more than --a3c.max_policy_lag versions "
           "old", "counter", old=("charts/rollouts_dropped_for_lag",)),
    Metric("experience/rollouts_before_learning", "rollouts counted and dropped before --a3c.learning_starts",
           "counter", old=("charts/rollouts_before_learning",)),
    HOST_TO_DEVICE,
)

# thesis 5.4: "16 learning threads", each its own game
ALGORITHM = Algorithm("a3c", network, A3CTrainer, "model", EPOCH_OBSERVATIONS, EVAL_OBSERVATIONS,
                      lambda cfg: cfg.a3c.rollout_steps, games=16, arrays=ARRAYS, config=(plugin.SECTION, A3CConfig),
                      progress=progress, metrics=METRICS)
