"""`doomfleet actor` / `python -m actor`: N actor worker processes that join a learner."""
from __future__ import annotations

import argparse
import sys

from common.config import ConfigError
from common.flags import add_options, read_options
from common.logs import add_log_level, setup_logging
from common.options import ActorOptions
from common.sockets import parse_address

DESCRIPTION = ("Start actor processes that play ViZDoom and stream experience to a learner. They take "
               "what they need from the learner (the game, its preprocessing, the network); a worker that "
               "dies is started again.")


def add_args(p: argparse.ArgumentParser) -> None:
    add_options(p, ActorOptions)
    add_log_level(p)


def run(args) -> int:
    from actor.supervisor import supervise

    try:
        o = read_options(args, ActorOptions)
        parse_address(o.learner)
    except (ConfigError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if o.keys:
        from common.security import KeysError, client_keys

        try:
            client_keys(o.keys)  # fail here, with the reason, rather than in every worker
        except KeysError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
    return supervise(o.learner, o.workers, None if o.seed < 0 else o.seed, o.pin_cpus, args.log_level,
                     keys_dir=o.keys or None, audit_dir=o.audit_dir or None, nice=o.nice,
                     health=(o.health_host, o.health_port) if o.health_port else None, stale_s=o.stale_s,
                     when_done=o.when_done)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m actor", description=DESCRIPTION)
    add_args(p)
    args = p.parse_args(argv)
    setup_logging(args.log_level)
    return run(args)
