"""LSTM-A3C's record in the registry (learner/algos/registry.py): what the learner needs of it."""
from __future__ import annotations

import dataclasses

from common.config import Config
from learner.algos.a3c import plugin
from learner.algos.a3c.config import A3CConfig
from learner.algos.a3c.trainer import EPOCH_OBSERVATIONS, EVAL_OBSERVATIONS, A3CTrainer, describe
from learner.algos.base import Algorithm, trunk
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


# thesis 5.4: "16 learning threads", each its own game
ALGORITHM = Algorithm("a3c", network, A3CTrainer, "model", EPOCH_OBSERVATIONS, EVAL_OBSERVATIONS,
                      lambda cfg: cfg.a3c.rollout_steps, games=16, arrays=ARRAYS, config=(plugin.SECTION, A3CConfig),
                      progress=progress)
