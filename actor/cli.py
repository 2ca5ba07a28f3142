"""`doomfleet actor` / `python -m actor`: N actor worker processes that join a learner."""
from __future__ import annotations

import argparse
import sys

from common.logs import add_log_level, setup_logging
from common.sockets import parse_address

DESCRIPTION = ("Start actor processes that play ViZDoom and stream experience to a learner. They take "
               "their whole configuration from the learner; a worker that dies is started again.")


def add_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--learner", required=True, metavar="tcp://HOST:PORT", help="the learner's control address")
    p.add_argument("--workers", type=int, default=1, help="actor processes to start (default: 1)")
    p.add_argument("--seed", type=int, default=None,
                   help="base seed (default: the run's seed); worker i uses seed + 1000*(i+1)")
    p.add_argument("--pin-cpus", choices=["auto", "none"], default="auto",
                   help="pin each worker and its game engine to one core, round-robin (default: auto)")
    p.add_argument("--keys", metavar="DIR", default=None,
                   help="this actor's CURVE key folder (OUT/actor1 from `doomfleet keys OUT`), for a learner "
                   "started with --service.keys")
    p.add_argument("--audit-dir", metavar="DIR", default=None,
                   help="append a digest of every transition sent to DIR/<actor id>.audit, to check a replay "
                   "snapshot against (common/audit.py; costs about 0.07 ms a step)")
    add_log_level(p)


def run(args) -> int:
    from actor.supervisor import supervise

    try:
        parse_address(args.learner)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.workers < 1:
        print("error: --workers must be at least 1", file=sys.stderr)
        return 2
    if args.keys:
        from common.security import KeysError, client_keys

        try:
            client_keys(args.keys)  # fail here, with the reason, rather than in every worker
        except KeysError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
    return supervise(args.learner, args.workers, args.seed, args.pin_cpus, args.log_level, keys_dir=args.keys,
                     audit_dir=args.audit_dir)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m actor", description=DESCRIPTION)
    add_args(p)
    args = p.parse_args(argv)
    setup_logging(args.log_level)
    return run(args)
