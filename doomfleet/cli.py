"""The `doomfleet` command: train (learner + actors here), learner, actor, report, watch, serve,
play, audit, keys."""
from __future__ import annotations

import argparse
import os
import sys

from actor import cli as actor_cli
from actor import watch
from common import security
from common.logs import setup_logging
from doomfleet import audit, report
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
    s = sub.add_parser("serve", help="the policy service from a checkpoint, without a learner",
                       description="Answer PolicyClient requests (doomfleet_client) with a checkpoint's policy: "
                       "dynamic batching, sessions for recurrent policies and raw screens.")
    s.add_argument("checkpoint", nargs="?", help="a checkpoint file (RUN/checkpoints/*.pt)")
    s.add_argument("--checkpoint", dest="checkpoint_flag", metavar="PATH", help="the same, as a flag")
    s.add_argument("--config", help="the run's config.json (default: the one beside the checkpoints folder)")
    s.add_argument("--host", default="127.0.0.1", help="interface to bind (default loopback)")
    s.add_argument("--port", type=int, default=5558, help="port to bind (default 5558)")
    s.add_argument("--max-batch", type=int, default=64, help="observations per forward pass at most")
    s.add_argument("--max-wait-ms", type=float, default=2.0, help="how long the first request waits for others")
    s.add_argument("--session-timeout-s", type=float, default=300.0, help="idle sessions are freed after this")
    s.add_argument("--no-batching", action="store_true", help="one forward pass per request (for comparison)")
    s.add_argument("--torch-threads", type=int, default=1, help="torch threads for the forward pass (default 1)")
    pl = sub.add_parser("play", help="play ViZDoom here, driven by a policy service through the client",
                        description="Play episodes of the served policy's scenario on this machine: each step's "
                        "raw screens go to the server, which answers with the action. Prints the scores.")
    pl.add_argument("--server", required=True, help="tcp://HOST:PORT of a learner's policy port (P+3) or `doomfleet serve`")
    pl.add_argument("--episodes", type=int, default=3)
    pl.add_argument("--seed", type=int, default=7)
    pl.add_argument("--epsilon", type=float, default=None, help="DQN exploration (default: the thesis's 0.05)")
    pl.add_argument("--timeout-s", type=float, default=5.0)
    au = sub.add_parser("audit", help="check a replay snapshot against the actors' --audit-dir records",
                        description=audit.__doc__, formatter_class=raw)
    audit.add_args(au)
    k = sub.add_parser("keys", help="make CURVE key pairs for a learner, its actors and policy clients",
                       description=security.__doc__, formatter_class=raw)
    k.add_argument("out", help="folder to write (OUT/learner, OUT/actor1, ..., OUT/client1, ...)")
    k.add_argument("--actors", type=int, default=1, help="actor key pairs (one per actor machine; default 1)")
    k.add_argument("--clients", type=int, default=1, help="policy client key pairs (default 1)")
    s.add_argument("--keys", metavar="DIR", help="CURVE: the learner key folder (OUT/learner); only its "
                   "authorized clients get in")
    s.add_argument("--insecure", action="store_true", help="allow a non-loopback --host without --keys")
    pl.add_argument("--keys", metavar="DIR", help="this client's CURVE key folder (OUT/client1)")
    for p in (r, w, s, pl, k, au):
        p.add_argument("--log-level", default="warning", help=argparse.SUPPRESS)
    return top


def _serve(args) -> int:
    import signal

    import torch
    import zmq

    from common.checkpoint import CheckpointError
    from common.config import ConfigError
    from common.sockets import bound
    from learner.policy_service import from_checkpoint

    args.checkpoint = args.checkpoint or args.checkpoint_flag
    if not args.checkpoint:
        print("doomfleet serve: give a checkpoint (RUN/checkpoints/*.pt)", file=sys.stderr)
        return 2
    if not args.keys and not security.is_loopback(args.host) and not args.insecure:
        print(f"refusing to serve on {args.host} without --keys (see `doomfleet keys`), or pass --insecure",
              file=sys.stderr)
        return 2
    try:
        server = from_checkpoint(args.checkpoint, args.config or watch.run_config_of(args.checkpoint),
                                 max_batch=args.max_batch, max_wait_ms=args.max_wait_ms,
                                 session_timeout_s=args.session_timeout_s)
        ctx = zmq.Context.instance()
        keys = security.server_keys(args.keys) if args.keys else None
        auth = security.authenticator(ctx, keys) if keys else None
        sock = bound(ctx, zmq.ROUTER, args.host, args.port, max_bytes=64 << 20, curve=keys)
    except (CheckpointError, ConfigError, OSError, security.KeysError) as e:
        print(f"cannot serve: {e}", file=sys.stderr)
        return 2
    except zmq.ZMQError as e:
        print(f"cannot listen on {args.host}:{args.port} ({e}); pick another --port", file=sys.stderr)
        return 2
    stop = []
    signal.signal(signal.SIGINT, lambda *a: stop.append(1))
    signal.signal(signal.SIGTERM, lambda *a: stop.append(1))
    torch.set_num_threads(args.torch_threads)
    print(f"serving {server.algo} policy v{server.version} of {args.checkpoint} on tcp://{args.host}:{args.port}",
          file=sys.stderr, flush=True)
    server.serve(sock, lambda: bool(stop), dynamic_batching=not args.no_batching)
    sock.close(linger=0)
    if auth is not None:
        auth.stop()
    print(f"answered {server.answered} observations in {server.batches} forward passes", file=sys.stderr)
    return 0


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
        return _serve(args)
    if args.command == "keys":
        if os.path.exists(os.path.join(args.out, "learner")):
            print(f"{args.out}/learner exists: keys are not overwritten; pick another folder", file=sys.stderr)
            return 2
        for folder in security.make_keys(args.out, args.actors, args.clients):
            print(folder)
        print(f"learner: --service.keys {args.out}/learner; actors: --keys {args.out}/actorN; "
              f"clients: PolicyClient(..., keys='{args.out}/clientN'). Copy each folder to its machine only.",
              file=sys.stderr)
        return 0
    if args.command == "play":
        from doomfleet.play import run as play_run

        return play_run(args)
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
