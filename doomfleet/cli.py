"""The `doomfleet` command: train, learner, actor."""
from __future__ import annotations

import argparse
import logging
import os
import signal
import subprocess
import sys

from common.config import Config, ConfigError, add_flags, flags_to_dict, load_toml, merge

log = logging.getLogger("doomfleet")

EPILOG = """Config precedence: defaults (the thesis's values) < --config FILE.toml < flags.
Units: an observation is one agent step (a stack of --env.history frames); a frame is one
rendered screen (the thesis's "time step", --env.frame_skip game tics)."""


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"],
                   help="logging verbosity (default: INFO)")


def _learner_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE.toml", help="TOML file with [env], [net], [dqn], [run], [service] tables")
    p.add_argument("--resume", metavar="RUN_DIR", help="continue the run in RUN_DIR from its last checkpoint "
                   "(its saved config is used; flags given here override it)")
    _common(p)
    add_flags(p)


def build_parser() -> argparse.ArgumentParser:
    fmt = argparse.ArgumentDefaultsHelpFormatter
    top = argparse.ArgumentParser(prog="doomfleet", description="Distributed DQN for ViZDoom from raw pixels: "
                                  "a learner service and actor workers over ZeroMQ.", epilog=EPILOG)
    sub = top.add_subparsers(dest="command", required=True, metavar="COMMAND")
    t = sub.add_parser("train", help="learner and actor processes on this machine (the main job)",
                       description="Start a learner and --workers actor processes on this machine and train "
                       "until the observation budget is spent. Ctrl-C stops everything after a final checkpoint.",
                       epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    t.add_argument("--workers", type=int, default=len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
                   help="actor processes to start (default: one per core)")
    t.add_argument("--pin-cpus", choices=["auto", "none"], default="auto",
                   help="pin each actor (and its game engine) to one core, round-robin (default: auto)")
    _learner_args(t)
    l_ = sub.add_parser("learner", help="the learner service alone; actors join it over the network",
                        description="Run the learner service. Actors join with `doomfleet actor --learner "
                        "tcp://THIS_HOST:PORT`. Bind --service.host 0.0.0.0 to accept other machines.",
                        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    _learner_args(l_)
    a = sub.add_parser("actor", help="N actor worker processes that join a learner",
                       description="Start actor processes that play ViZDoom and stream experience to a "
                       "learner. They take their whole configuration from the learner.")
    a.add_argument("--learner", required=True, metavar="tcp://HOST:PORT", help="the learner's control address")
    a.add_argument("--workers", type=int, default=1, help="actor processes to start (default: 1)")
    a.add_argument("--seed", type=int, default=None, help="base seed (default: the run's seed); worker i uses seed + 1000*(i+1)")
    a.add_argument("--pin-cpus", choices=["auto", "none"], default="auto",
                   help="pin each worker to one core, round-robin (default: auto)")
    _common(a)
    return top


def resolve_config(args) -> tuple[Config, bool]:
    """Defaults < TOML < flags; with --resume, the run's saved config < flags."""
    from learner import rundir

    overrides = flags_to_dict(args)
    if args.resume:
        cfg = rundir.load_config(args.resume)
        if args.config:
            merge(cfg, load_toml(args.config), f"{args.config}: ")
    else:
        cfg = Config()
        if args.config:
            merge(cfg, load_toml(args.config), f"{args.config}: ")
    merge(cfg, overrides, "flag ")
    return cfg, bool(args.resume)


def probe_env(cfg: Config):
    """Open the game once to learn the observation shape and action names the learner's
    network must fit."""
    from actor.env import DoomEnv

    env = DoomEnv(cfg.env, seed=0)
    try:
        return env.obs_spec(), env.action_names
    finally:
        env.close()


def run_learner(args, actor_cmd: list | None = None) -> int:
    from actor.env import EnvError
    from common.checkpoint import CheckpointError
    from learner import rundir
    from learner.service import Learner

    cfg, resume = resolve_config(args)
    spec, actions = probe_env(cfg)
    run_dir = args.resume.rstrip("/") if resume else rundir.create(cfg)
    log.info("run directory %s", run_dir)
    try:
        learner = Learner(cfg, run_dir, spec, actions, resume=resume)
    except CheckpointError as e:
        log.error("cannot resume: %s", e)
        return 2
    if resume:  # only once the checkpoint is known to fit the (possibly overridden) config
        rundir.save_config(run_dir, cfg)
    children = []

    def _stop(signum, frame):
        learner.stopping = True

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    if actor_cmd:
        address = f"tcp://127.0.0.1:{cfg.service.port}"
        children.append(subprocess.Popen([sys.executable, "-m", "actor", "--learner", address, *actor_cmd],
                                         start_new_session=True))
    try:
        learner.run()
    finally:
        for c in children:
            if c.poll() is None:
                c.send_signal(signal.SIGTERM)
        for c in children:
            try:
                c.wait(15)
            except subprocess.TimeoutExpired:
                os.killpg(c.pid, signal.SIGKILL)
                c.wait()
    log.info("done: %s", run_dir)
    return 0


def main(argv=None) -> int:
    from actor.env import EnvError

    args = build_parser().parse_args(argv)
    from common.logs import setup_logging

    setup_logging(args.log_level)
    try:
        if args.command == "actor":
            from actor.supervisor import supervise

            from common.sockets import parse_address
            parse_address(args.learner)
            return supervise(args.learner, args.workers, args.seed, args.pin_cpus, args.log_level)
        if args.command == "learner":
            return run_learner(args)
        if args.command == "train":
            return run_learner(args, ["--workers", str(args.workers), "--pin-cpus", args.pin_cpus,
                                      "--log-level", args.log_level])
    except (ConfigError, ValueError, EnvError) as e:
        log.error("%s", e)
        return 2
    return 1


if __name__ == "__main__":
    sys.exit(main())
