"""The `doomfleet` command: train (learner + actors here), learner, actor, report, watch."""
from __future__ import annotations

import argparse
import os
import sys

from actor import cli as actor_cli
from actor import watch
from common.logs import setup_logging
from doomfleet import report
from learner import cli as learner_cli


A3C_ACTORS = 16  # thesis 5.4: "16 learning threads"


def _cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def build_parser() -> argparse.ArgumentParser:
    top = argparse.ArgumentParser(prog="doomfleet", description="Distributed DQN and LSTM-A3C for ViZDoom from raw pixels: "
                                  "a learner service and actor workers over ZeroMQ.", epilog=learner_cli.EPILOG)
    sub = top.add_subparsers(dest="command", required=True, metavar="COMMAND")
    raw = argparse.RawDescriptionHelpFormatter
    t = sub.add_parser("train", help="learner and actor processes on this machine (the main job)",
                       description="Start a learner and --workers actor processes on this machine and train "
                       "until the observation budget is spent. Ctrl-C stops everything after a final checkpoint.",
                       epilog=learner_cli.EPILOG, formatter_class=raw)
    t.add_argument("--workers", type=int, default=None,
                   help="actor processes to start (default: one per core for dqn, 16 for a3c as in thesis 5.4)")
    t.add_argument("--pin-cpus", choices=["auto", "none"], default="auto",
                   help="pin each actor (and its game engine) to one core, round-robin (default: auto)")
    learner_cli.add_args(t)
    l_ = sub.add_parser("learner", help="the learner service alone; actors join it over the network",
                        description=learner_cli.DESCRIPTION, epilog=learner_cli.EPILOG, formatter_class=raw)
    learner_cli.add_args(l_)
    a = sub.add_parser("actor", help="N actor worker processes that join a learner", description=actor_cli.DESCRIPTION)
    actor_cli.add_args(a)
    r = sub.add_parser("report", help="plots (PNG) and a markdown table of runs' epochs",
                       description=report.__doc__, formatter_class=raw)
    report.add_args(r)
    w = sub.add_parser("watch", help="play episodes with a checkpoint and record a video",
                       description=watch.__doc__, formatter_class=raw)
    watch.add_args(w)
    for p in (r, w):
        p.add_argument("--log-level", default="warning", help=argparse.SUPPRESS)
    return top


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(args.log_level)
    if args.command == "actor":
        return actor_cli.run(args)
    if args.command == "learner":
        return learner_cli.run(args)
    if args.command == "report":
        return report.run(args)
    if args.command == "watch":
        return watch.run(args)
    # train: the learner here, and `python -m actor` pointed at it
    def actors(cfg):
        if cfg.run.algo == "random":
            return []  # the baseline plays only in its evaluations
        workers = args.workers or (A3C_ACTORS if cfg.run.algo == "a3c" else _cores())
        return [[sys.executable, "-m", "actor", "--learner", f"tcp://127.0.0.1:{cfg.service.port}", "--workers",
                 str(workers), "--pin-cpus", args.pin_cpus, "--log-level", args.log_level]]

    return learner_cli.run(args, children=actors)


if __name__ == "__main__":
    sys.exit(main())
