"""`doomfleet serve CHECKPOINT|RUN`: the policy service (serving/) from a checkpoint, without a
learner. Given a run directory it waits for the run's first checkpoint and then serves the
newest one as the learner writes them (serving/follow.py). Its options are
common.options.ServeOptions and the config's [policy] section."""
from __future__ import annotations

import sys

from common import security
from common.config import ConfigError, PolicyConfig
from common.flags import read_options
from common.options import ServeOptions


def run(args) -> int:
    import torch
    import zmq

    from actor.watch import run_config_of
    from common.checkpoint import CheckpointError, latest_file
    from common.devices import resolve
    from common.sockets import bound
    from common.stopping import stop_on_signals
    from serving import from_checkpoint
    from serving.follow import Follower, first_checkpoint, is_run_path

    try:
        o = read_options(args, ServeOptions, checkpoint=args.checkpoint)
        policy = read_options(args, PolicyConfig)
        device = resolve(o.device, "--device")
    except ConfigError as e:
        print(f"doomfleet serve: {e}", file=sys.stderr)
        return 2
    if not o.checkpoint:
        print("doomfleet serve: give a checkpoint (RUN/checkpoints/*.pt), or a run directory for its latest",
              file=sys.stderr)
        return 2
    if not o.keys and not security.is_loopback(o.host) and not o.insecure:
        print(f"refusing to serve on {o.host} without --keys (see `doomfleet keys`), or pass --insecure",
              file=sys.stderr)
        return 2
    stop = stop_on_signals()
    follow = is_run_path(o.checkpoint)
    if follow:  # a run: its first checkpoint may be minutes away (the learner writes it)
        print(f"waiting for the first checkpoint of {o.checkpoint}", file=sys.stderr, flush=True)
        if first_checkpoint(o.checkpoint, stop) is None:
            return 0
    try:
        ckpt = latest_file(o.checkpoint)  # a run directory or checkpoints folder: its latest checkpoint
        server = from_checkpoint(ckpt, o.config or run_config_of(ckpt), policy, seed=o.seed, device=device.device)
        ctx = zmq.Context.instance()
        keys = security.server_keys(o.keys) if o.keys else None
        auth = security.authenticator(ctx, keys) if keys else None
        sock = bound(ctx, zmq.ROUTER, o.host, o.port, max_bytes=(policy.max_message_mb << 20) + (1 << 20), curve=keys, domain=security.CLIENTS)
    except (CheckpointError, ValueError, OSError, security.KeysError) as e:
        print(f"cannot serve: {e}", file=sys.stderr)
        return 2
    except zmq.ZMQError as e:
        print(f"cannot listen on {o.host}:{o.port} ({e}); pick another --port", file=sys.stderr)
        return 2
    torch.set_num_threads(o.torch_threads)
    following = f"; following its newest checkpoint every {o.follow_s:g} s" if follow and o.follow_s > 0 else ""
    print(f"serving {server.algo} policy v{server.version} of {o.checkpoint} on tcp://{o.host}:{o.port} "
          f"({device.why}{following})",
          file=sys.stderr, flush=True)
    follower = Follower(o.checkpoint, server, ckpt, o.follow_s) if follow else None
    server.serve(sock, stop, tick=follower.poll if follower else None)
    sock.close(linger=0)
    if auth is not None:
        auth.stop()
    print(f"answered {server.answered} observations in {server.batches} forward passes", file=sys.stderr)
    return 0
