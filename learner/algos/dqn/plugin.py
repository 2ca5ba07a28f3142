"""What every process of a run needs of DQN, registered when this module is imported: its
config section [dqn], and its heads `q` and `dueling` with their epsilon-greedy acting rule.

The learner imports it with DQN's record (algorithm.py); actors, evaluators and the policy
service load it as a plugin (the `doomfleet.plugins` entry point `dqn`, pyproject.toml;
common/plugins.py). So it imports common and this folder's actor-side modules (config.py,
networks.py, acting.py) only, never the trainer."""
from __future__ import annotations

from common.config import register_section
from common.networks import register_head
from learner.algos.dqn.acting import QActing
from learner.algos.dqn.config import DQNConfig
from learner.algos.dqn.networks import DuelingQNetwork, QNetwork

SECTION = "dqn"

register_section(SECTION, DQNConfig)
register_head("q", QNetwork, QActing)
register_head("dueling", DuelingQNetwork, QActing)
