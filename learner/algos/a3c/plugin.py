"""What every process of a run needs of LSTM-A3C, registered when this module is imported: its
config section [a3c], and its head `lstm_actor_critic` (whose descriptions carry `lstm_size`)
with its sampling acting rule.

The learner imports it with A3C's record (algorithm.py); actors, evaluators and the policy
service load it as a plugin (the `doomfleet.plugins` entry point `a3c`, pyproject.toml;
common/plugins.py). So it imports common and this folder's actor-side modules (config.py,
networks.py, acting.py) only, never the trainer."""
from __future__ import annotations

from common.config import register_section
from common.networks import register_head
from learner.algos.a3c.acting import LSTMActing
from learner.algos.a3c.config import A3CConfig
from learner.algos.a3c.networks import RecurrentActorCritic

SECTION = "a3c"
HEAD = "lstm_actor_critic"

register_section(SECTION, A3CConfig)
register_head(HEAD, RecurrentActorCritic, LSTMActing, sizes=("lstm_size",))
