"""The `doomfleet` command: train (learner + actors here), learner, actor, evaluate, report,
watch, serve, play, audit, keys."""
from __future__ import annotations

import argparse
import os
import sys

from actor import cli as actor_cli
from actor import evaluate, watch
from common import security
from common.config import PolicyConfig
from common.flags import add_options, read_options
from common.cores import available_cores
from common.logs import setup_logging
from common.options import KeysOptions, ServeOptions, TrainOptions
from doomfleet import audit, play, report, serve
from learner.algos import registry as algorithms
from learner import cli as learner_cli


def build_parser() -> argparse.ArgumentParser:
    top = argparse.ArgumentParser(prog="doomfleet", description="Distributed DQN and LSTM-A3C for ViZDoom from raw pixels: "
                                  "a learner service and actor workers over ZeroMQ.", epilog=learner_cli.EPILOG)
    sub = top.add_subparsers(dest="command", required=True, metavar="COMMAND")
    raw = argparse.RawDescriptionHelpFormatter
    t = sub.add_parser("train", help="learner and actor processes on this machine (the main job)",
                       description="Start a learner and --workers actor processes on this machine and train "
                       "until the observation budget is spent. Ctrl-C stops everything after a final checkpoint.",
                       epilog=learner_cli.EPILOG, formatter_class=raw)
    add_options(t, TrainOptions, "actors")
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
    e = sub.add_parser("evaluate", help="play a checkpoint (or the random policy) and write its scores",
                       description=evaluate.__doc__, formatter_class=raw)
    evaluate.add_args(e)
    s = sub.add_parser("serve", help="the policy service from a checkpoint, without a learner",
                       description="Answer PolicyClient requests (doomfleet_client) with a checkpoint's policy: "
                       "dynamic batching, sessions for recurrent policies and raw screens.")
    s.add_argument("checkpoint", nargs="?", help="a checkpoint file (RUN/checkpoints/*.pt), or a run directory: its latest checkpoint")
    add_options(s, ServeOptions, "serve")
    add_options(s, PolicyConfig, "[policy]")
    pl = sub.add_parser("play", help="play ViZDoom here, driven by a policy service through the client",
                        description="Play episodes of the served policy's scenario on this machine: each step's "
                        "raw screens go to the server, which answers with the action. Prints the scores.")
    play.add_args(pl)
    au = sub.add_parser("audit", help="check a replay snapshot against the actors' --audit-dir records",
                        description=audit.__doc__, formatter_class=raw)
    audit.add_args(au)
    k = sub.add_parser("keys", help="make CURVE key pairs for a learner, its actors and policy clients",
                       description=security.__doc__, formatter_class=raw)
    k.add_argument("out", help="folder to write (OUT/learner, OUT/actor1, ..., OUT/client1, ...)")
    add_options(k, KeysOptions)
    for p in (r, w, s, pl, k, au):  # (evaluate has its own)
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
    if args.command == "audit":
        return audit.run(args)
    if args.command == "watch":
        return watch.run(args)
    if args.command == "serve":
        return serve.run(args)
    if args.command == "evaluate":
        return evaluate.run(args)
    if args.command == "keys":
        o = read_options(args, KeysOptions)
        add = bool(o.add_actors or o.add_clients)
        if os.path.exists(os.path.join(args.out, "learner")) and not add:
            print(f"{args.out}/learner exists: keys are not overwritten; pick another folder, or add pairs "
                  f"to it with --add-actors N or --add-clients N", file=sys.stderr)
            return 2
        try:
            pairs = (o.add_actors, o.add_clients) if add else (o.actors, o.clients)
            for folder in security.make_keys(args.out, *pairs, add=add):
                print(folder)
        except security.KeysError as e:
            print(e, file=sys.stderr)
            return 2
        print(f"learner: --service.keys {args.out}/learner; doomfleet serve: --keys {args.out}/policy; actors: --keys "
              f"{args.out}/actorN; clients: PolicyClient(..., keys='{args.out}/clientN') (server_key='policy.key' for "
              f"doomfleet serve). Copy each folder to its machine only.",
              file=sys.stderr)
        return 0
    if args.command == "play":
        return play.run(args)
    return _train(args)


def actor_processes(cfg, workers: int = 0) -> int:
    """The actor processes `doomfleet train` starts beside its learner: `workers` if given; for a
    learner on a GPU, one per core but one (the core that feeds the GPU); else enough for the
    algorithm's games at --run.games_per_actor each, else one per core. A baseline trains
    nothing and plays only in its evaluations: none."""
    from common.devices import resolve

    algorithm = algorithms.of(cfg)
    if not algorithm.trains:
        return 0
    if workers:
        return workers
    if resolve(cfg.run.device).cuda:
        return max(1, available_cores() - 1)
    if algorithm.games:
        return -(-algorithm.games // cfg.run.games_per_actor)
    return available_cores()


def _train(args) -> int:
    """The learner here, and `python -m actor` pointed at it."""
    from common.config import ConfigError

    try:
        o = read_options(args, TrainOptions)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2

    def workers(cfg) -> int:
        return actor_processes(cfg, o.workers)

    def actors(cfg):
        n = workers(cfg)
        return [[sys.executable, "-m", "actor", "--learner", f"tcp://127.0.0.1:{cfg.service.port}", "--workers",
                 str(n), "--pin-cpus", o.pin_cpus, "--nice", str(o.actor_nice), "--log-level", args.log_level]] if n else []

    return learner_cli.run(args, children=actors, beside=workers)


if __name__ == "__main__":
    sys.exit(main())
