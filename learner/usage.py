"""The learner's command line, without the learner: `doomfleet` builds its parsers from this
(its `--help` answers without torch; a command's flags are the config sections this process
knows, its algorithms' among them, common.config.known_sections); learner/cli.py runs what it
parsed."""
from __future__ import annotations

import argparse

from common.config import known_sections
from common.flags import add_flags
from common.logs import add_log_level

DESCRIPTION = ("Run the learner service. Actors join with `doomfleet actor --learner tcp://THIS_HOST:PORT`. "
               "Bind --service.host 0.0.0.0 to accept other machines.")
EPILOG = """Config precedence: defaults (the thesis's values) < --config FILE.toml < flags.
Units: an observation is one agent step (a stack of --env.history frames); a frame is one
rendered screen (the thesis's "time step", --env.frame_skip game tics)."""


def add_args(p: argparse.ArgumentParser) -> None:
    tables = ", ".join(f"[{name}]" for name in known_sections())
    p.add_argument("--config", metavar="FILE.toml", help=f"TOML file with {tables} tables")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--resume", metavar="RUN_DIR", help="continue the run in RUN_DIR from its last checkpoint "
                       "(its saved config is used; flags given here override it)")
    where.add_argument("--run-dir", metavar="RUN_DIR", help="the run in RUN_DIR: resumed from its last checkpoint if it "
                       "holds one (as --resume), else started there; for a learner that may be rescheduled onto "
                       "the same volume (a Kubernetes StatefulSet, a systemd unit)")
    add_log_level(p)
    add_flags(p)
