"""`doomfleet learner` / `python -m learner`: the learner service."""
from __future__ import annotations

import argparse
import logging
import os
import signal
import subprocess
import sys

from common.checkpoint import CheckpointError
from common.config import Config, ConfigError
from common.flags import layered
from common.logs import setup_logging
from common.scenario import ScenarioError, button_names, obs_spec
from common.stopping import die_with_parent, stop_on_signals
from learner import lockstep
from learner.algos import registry
from learner.algos.group import Group
from learner.placement import Placement, place
from learner.run import rundir
from learner.run.evaluations import random_baseline
from learner.service import Learner
from learner.usage import DESCRIPTION, EPILOG, add_args

log = logging.getLogger("learner")


def resumed_run(args) -> str | None:
    """The run directory to resume: --resume's, or --run-dir's once it holds a checkpoint."""
    run_dir = getattr(args, "run_dir", None)
    if args.resume:
        return args.resume.rstrip("/")
    return run_dir.rstrip("/") if run_dir and rundir.has_checkpoint(run_dir) else None


def resolve_config(args) -> Config:
    """Defaults < TOML < flags; resuming, the run's saved config < TOML < flags."""
    resume = resumed_run(args)
    return layered(rundir.load_config(resume) if resume else Config(), args)


def compose(cfg: Config, run_dir: str, spec, action_names: list, resume: bool = False, beside: int = 0,
            group: Group | None = None, run_id: str | None = None, placement: Placement | None = None) -> Learner:
    """The learner service with its hooks: the policy service beside it on port+3 (serving/),
    unless --service.policy_service false. beside: actor processes on this host (Learner);
    group, run_id: a rank of a learner group (learner/lockstep.py); placement: its ports and
    device, resolved once (learner/placement.py; by default from the settings)."""
    placement = placement or place(cfg)
    hooks = ()
    if cfg.service.policy_service:
        from serving.hook import PolicyHook
        from serving.server import PolicyServer

        net, _ = registry.of(cfg).network(cfg, spec)
        server = PolicyServer(cfg.env, cfg.run.algo, net, action_names, cfg.policy, seed=cfg.run.seed,
                              device=placement.device.device)
        hooks = (PolicyHook(server, placement.ports.policy),)
    return Learner(cfg, run_dir, spec, action_names, resume=resume, hooks=hooks, beside=beside, group=group,
                   run_id=run_id, placement=placement)


def _as_torchrun(cfg: Config, where: lockstep.Place, argv: list):
    """`doomfleet learner --group.learners K` on one host, with no rank given: become torchrun's
    elastic agent for K ranks of this same command (each reads its rank from RANK). When a rank
    fails, the agent stops the others and starts the group again, --group.restarts times at
    most; each rank then resumes from the newest turn all hold (learner/lockstep.common_turn)."""
    argv = argv[1:] if argv[:1] == ["learner"] else argv  # `doomfleet learner ...`: the same flags
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nnodes", "1",
           "--nproc-per-node", str(where.size), "--max-restarts", str(cfg.group.restarts),
           "--shutdown-timeout", "180",  # (its default 30 s could kill a rank writing its final checkpoint)
           "-m", "learner", *argv]
    log.info("starting %d learner ranks under torchrun (restarted together up to %d times)", where.size,
             cfg.group.restarts)
    os.execv(sys.executable, cmd)


def _stop(procs: list) -> None:
    """SIGTERM, then SIGKILL after 15 s, to processes started beside the learner."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in procs:
        try:
            p.wait(15)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def _group_run_dir(args, cfg: Config, where: lockstep.Place) -> tuple:
    """(this rank's run directory, the group's run id, whether it resumes): the group's is
    --run-dir or --resume RUN, named the same on every rank; rank r > 0 keeps its records in
    RUN/rank{r}."""
    run = (args.resume or getattr(args, "run_dir", None) or "").rstrip("/")
    if not run:
        raise ConfigError("a group of learners needs one run directory every rank is given: --run-dir RUN")
    mine = run if where.lead else os.path.join(run, f"rank{where.rank}")
    if rundir.has_checkpoint(mine):
        return mine, os.path.basename(run), True
    if args.resume:
        raise ConfigError(f"--resume {run}: rank {where.rank} finds no checkpoint in {mine}")
    return rundir.create_at(mine, cfg), os.path.basename(run), False


def run(args, children=None, beside=None) -> int:
    """Run the learner. `children(cfg, placement)` may give commands to start beside it (the
    actors of `doomfleet train`); they are stopped (SIGTERM, then SIGKILL) when the learner is
    done. `beside(cfg, placement)`: how many actor processes they start on this host (their
    cores are theirs)."""
    try:
        cfg = resolve_config(args)
        algorithm = registry.of(cfg)
        where, group, run_id = lockstep.place(cfg), None, None
        placement = place(cfg, where)  # a device this host lacks: said now, before a run directory is made
        spec, actions = obs_spec(cfg.env), button_names(cfg.env)
        if where is not None:
            if children is not None:
                raise ConfigError("doomfleet train runs one learner: start a group with `doomfleet learner "
                                  "--group.learners K --run-dir RUN` and its actors with `doomfleet actor`")
            if cfg.group.rank < 0 and "RANK" not in os.environ:
                _as_torchrun(cfg, where, getattr(args, "argv", None) or sys.argv[1:])  # does not return
            run_dir, run_id, resume = _group_run_dir(args, cfg, where)
            log.info("rank %d of a group of %d learners, meeting at %s", where.rank, where.size, where.rendezvous)
            group = Group.join(where.rendezvous, where.rank, where.size, device=placement.device.device,
                               timeout_s=cfg.group.timeout_s)
        else:
            resume = resumed_run(args)
            if resume:
                run_dir = resume
            elif getattr(args, "run_dir", None):
                run_dir = rundir.create_at(args.run_dir.rstrip("/"), cfg)
            else:
                run_dir = rundir.create(cfg)
        if not algorithm.trains:
            return _baseline(cfg, run_dir)
        learner = compose(cfg, run_dir, spec, actions, resume=bool(resume),
                          beside=beside(cfg, placement) if beside else 0, group=group, run_id=run_id,
                          placement=placement)
    except (ConfigError, ScenarioError) as e:
        log.error("%s", e)
        return 2
    except CheckpointError as e:
        log.error("cannot resume: %s", e)
        return 2
    if resume:  # only once the checkpoint is known to fit the (possibly overridden) config
        rundir.save_config(run_dir, cfg)
    log.info("run directory %s", run_dir)
    stop_on_signals(lambda: setattr(learner, "stopping", True))
    # the actors stop with the learner, even one killed outright (they would wait for it, and join the next run here)
    procs = [subprocess.Popen(c, start_new_session=True, preexec_fn=die_with_parent)
             for c in (children(cfg, placement) if children else [])]
    try:
        learner.run()
    finally:
        if group is not None:
            Group.leave()
        _stop(procs)
    if learner.final_failed:  # an orchestrator starts it again, and it resumes from the last good checkpoint
        return 1
    log.info("done: %s", run_dir)
    return 0


def _baseline(cfg: Config, run_dir: str) -> int:
    """An algorithm that trains nothing (the random policy): each epoch is an evaluation."""
    size = registry.eval_size(cfg)
    log.info("run directory %s: %s-policy baseline, %d epochs of %d evaluation observations", run_dir,
             cfg.run.algo, cfg.run.epochs, size)
    rc = random_baseline(cfg, run_dir, size, should_stop=stop_on_signals())
    log.info("done: %s", run_dir)
    return rc


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m learner", description=DESCRIPTION, epilog=EPILOG,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_args(p)
    args = p.parse_args(argv)
    setup_logging(args.log_level)
    return run(args)
