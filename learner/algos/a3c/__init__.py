"""LSTM-A3C (thesis 4.2, 5.4): losses.py (the actor-critic loss and n-step returns),
vtrace.py (V-trace, IMPALA's off-policy correction), rollouts.py (admitted chunks become
rollouts with their stacks rebuilt), trainer.py (the update and the trainer). ALGORITHM is its
record in the registry."""
from __future__ import annotations

import dataclasses

from common.config import Config
from learner.algos.a3c.trainer import EPOCH_OBSERVATIONS, EVAL_OBSERVATIONS, A3CTrainer, describe
from learner.algos.base import Algorithm, trunk
from protos.experience import ObsSpec


def network(cfg: Config, spec: ObsSpec) -> tuple:
    # rollouts carry the LSTM state at their start, of this size
    return describe(trunk(cfg, spec), cfg.a3c), dataclasses.replace(spec, lstm_layers=1, lstm_size=cfg.a3c.lstm_size)


# thesis 5.4: "16 learning threads", each its own game
ALGORITHM = Algorithm("a3c", network, A3CTrainer, "model", EPOCH_OBSERVATIONS, EVAL_OBSERVATIONS,
                      lambda cfg: cfg.a3c.rollout_steps, games=16, arrays=("behaviour_logp", "lstm_h", "lstm_c"))
