"""The `doomfleet` command: train (learner + actors here), learner, actor, evaluate, report,
watch, export, serve, play, audit, keys. A command's module is imported only when that command runs (or
asks for its --help): `doomfleet keys` or `doomfleet actor` never waits for torch to load."""
from __future__ import annotations

import argparse
import importlib
import os
import sys

from common.config import PolicyConfig
from common.cores import available_cores
from common.flags import add_options, read_options
from common.logs import setup_logging
from common.options import KeysOptions, ServeOptions, TrainOptions
from learner import usage as learner_usage

RAW = argparse.RawDescriptionHelpFormatter
# command: (its one line in `doomfleet --help`, the module that runs it)
COMMANDS = {
    "train": ("learner and actor processes on this machine (the main job)", "learner.cli"),
    "learner": ("the learner service alone; actors join it over the network", "learner.cli"),
    "actor": ("N actor worker processes that join a learner", "actor.cli"),
    "report": ("plots (PNG) and a markdown table of runs' epochs", "doomfleet.report"),
    "study": ("tune a preset: Optuna's trials, each a run, on any number of workers", "doomfleet.study.cli"),
    "watch": ("play episodes with a checkpoint and record a video", "actor.watch"),
    "evaluate": ("play a checkpoint (or the random policy) and write its scores", "actor.evaluate"),
    "export": ("a trained agent as a folder: ONNX, safetensors, a model card; it runs without torch", "doomfleet.export"),
    "serve": ("the policy service from a checkpoint, without a learner", "doomfleet.serve"),
    "play": ("play ViZDoom here, driven by a policy service through the client", "doomfleet.play"),
    "audit": ("check a replay snapshot against the actors' --audit-dir records", "doomfleet.audit"),
    "keys": ("make CURVE key pairs for a learner, its actors and policy clients", "common.security"),
}


def _describe(name: str, p: argparse.ArgumentParser, module) -> None:
    """The flags and description of command `name`, whose module is `module`."""
    if name in ("train", "learner"):
        p.description = ("Start a learner and --workers actor processes on this machine and train until the "
                         "observation budget is spent. Ctrl-C stops everything after a final checkpoint."
                         if name == "train" else learner_usage.DESCRIPTION)
        p.epilog, p.formatter_class = learner_usage.EPILOG, RAW
        if name == "train":
            add_options(p, TrainOptions, "actors")
        learner_usage.add_args(p)
    elif name == "actor":
        p.description = module.DESCRIPTION
        module.add_args(p)
    elif name == "serve":
        p.description = ("Answer PolicyClient requests (doomfleet_client) with a checkpoint's policy: dynamic "
                         "batching, sessions for recurrent policies and raw screens.")
        p.add_argument("checkpoint", nargs="?", help="a checkpoint file (RUN/checkpoints/*.pt), or a run directory: its latest checkpoint")
        add_options(p, ServeOptions, "serve")
        add_options(p, PolicyConfig, "[policy]")
    elif name == "play":
        p.description = ("Play episodes of the served policy's scenario on this machine: each step's raw screens "
                         "go to the server, which answers with the action. Prints the scores.")
        module.add_args(p)
    elif name == "keys":
        p.description, p.formatter_class = module.__doc__, RAW
        p.add_argument("out", help="folder to write (OUT/learner, OUT/actor1, ..., OUT/client1, ...)")
        add_options(p, KeysOptions)
    else:  # report, watch, evaluate, audit: their module's docstring and flags
        p.description, p.formatter_class = module.__doc__, RAW
        module.add_args(p)
    if name in ("report", "watch", "serve", "play", "keys", "audit"):  # (evaluate and study have their own)
        # serve says which checkpoint it follows (info); the others speak only of trouble
        p.add_argument("--log-level", default="info" if name == "serve" else "warning", help=argparse.SUPPRESS)


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """Every command's parser; with `only`, that command's flags alone (the others are listed
    by name and one line, and their modules are not imported; "": no command's)."""
    top = argparse.ArgumentParser(prog="doomfleet", description="Distributed DQN and LSTM-A3C for ViZDoom from raw pixels: "
                                  "a learner service and actor workers over ZeroMQ.", epilog=learner_usage.EPILOG)
    sub = top.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (line, module) in COMMANDS.items():
        p = sub.add_parser(name, help=line)
        if only is None or only == name:
            _describe(name, p, importlib.import_module(module))
    return top


def _command_of(argv: list) -> str:
    """The command named on the command line (its first word), or "" for none (`doomfleet
    --help`, a mistyped command: argparse answers from the names alone)."""
    return argv[0] if argv and argv[0] in COMMANDS else ""


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(_command_of(argv)).parse_args(argv)
    setup_logging(args.log_level)
    if args.command == "train":
        return _train(args, argv[1:])
    if args.command == "keys":
        return _keys(args)
    return importlib.import_module(COMMANDS[args.command][1]).run(args)


def _keys(args) -> int:
    from common import security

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


def actor_processes(cfg, workers: int = 0, cuda: bool = False) -> int:
    """The actor processes `doomfleet train` starts beside its learner: `workers` if given; for a
    learner on a GPU, one per core but one (the core that feeds the GPU); else enough for the
    algorithm's games at --run.games_per_actor each, else one per core. A baseline trains
    nothing and plays only in its evaluations: none. cuda: the learner computes on a GPU (its
    placement says)."""
    from learner.algos import registry

    algorithm = registry.of(cfg)
    if not algorithm.trains:
        return 0
    if workers:
        return workers
    if cuda:
        return max(1, available_cores() - 1)
    if algorithm.games:
        return -(-algorithm.games // cfg.run.games_per_actor)
    return available_cores()


def _train(args, argv: list) -> int:
    """The learner here, and `python -m actor` pointed at it (with --seeds N, one such run per
    seed, one after another: doomfleet/seeds.py). argv: the command line after `train`."""
    from common.config import ConfigError

    try:
        o = read_options(args, TrainOptions)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if o.seeds > 1:
        from doomfleet import seeds

        return seeds.run(args, argv, o.seeds)

    def workers(cfg, placement) -> int:
        return actor_processes(cfg, o.workers, cuda=placement.device.cuda)

    def actors(cfg, placement):
        n = workers(cfg, placement)
        return [[sys.executable, "-m", "actor", "--learner", f"tcp://127.0.0.1:{placement.ports.control}", "--workers",
                 str(n), "--pin-cpus", o.pin_cpus, "--nice", str(o.actor_nice), "--log-level", args.log_level]] if n else []

    from learner import cli as learner_cli

    return learner_cli.run(args, children=actors, beside=workers)


if __name__ == "__main__":
    sys.exit(main())
