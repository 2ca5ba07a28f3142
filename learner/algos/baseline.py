"""The random-policy baseline, `--run.algo random`: nothing trains; each epoch is the uniform
random policy (common/acting.py's `uniform` head: no network) evaluated like a learned one, so
every figure has something to compare with (learner/run/evaluations.py). Its sizes are those
of the thesis's DQN runs (5.4), beside which it is reported."""
from __future__ import annotations

from common.config import Config
from learner.algos.base import Algorithm, trunk
from protos.experience import ObsSpec

EPOCH_OBSERVATIONS = 50_000  # thesis 5.4: an epoch, in observations
EVAL_OBSERVATIONS = 10_000  # thesis 5.4: one evaluation, in observations


def network(cfg: Config, spec: ObsSpec) -> tuple:
    return {**trunk(cfg, spec), "head": "uniform"}, spec  # never given weights


ALGORITHM = Algorithm("random", network, None, None, EPOCH_OBSERVATIONS, EVAL_OBSERVATIONS,
                      lambda cfg: cfg.run.chunk_steps)
