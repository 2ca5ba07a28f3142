"""Starts N actor processes and keeps them running: a worker that dies is started again, with a
back-off that grows with its quick deaths and starts over once it has run a minute; one that
exits cleanly (the run is over) is not, nor one that cannot run with the learner's settings (then
the supervisor exits 1, once the others are done). SIGINT/SIGTERM stop them all, and the
supervisor exits 128 + the signal's number: only "the run is over" is a success. A stop sent to
every process at once (systemd's) restarts none; workers outlive the fork server that started
them, if it is killed; and a supervisor killed outright leaves no worker behind: each stops
when it sees its supervisor gone (actor/process.py, stop_when_orphaned)."""
from __future__ import annotations

import logging
import multiprocessing as mp
import os
import signal
import time

from actor.exits import CONFIG_EXIT, NEW_RUN_EXIT, WEDGED_EXIT
from actor.health import SupervisorHealth
from common import actor_metrics
from common.cores import own_cores
from common.stopping import stop_on_signals

log = logging.getLogger("actors")

HEALTHY_S = 60.0  # a worker that ran this long before dying restarts without back-off


def kill_group(pid: int) -> None:
    """Kill what is left of a worker's process group (its game engine, if the worker died
    without closing it)."""
    try:
        os.killpg(pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def pid_runs(pid: int) -> bool:
    """Whether a process with this pid runs (and is not a zombie waiting to be reaped)."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            return fh.read().rsplit(b")", 1)[1].split()[0] != b"Z"
    except (OSError, IndexError):
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            pass
        return True


def running(p) -> bool:
    """Whether worker p runs. Its exit code reaches the supervisor through the fork server that
    forked it; with that server gone (a SIGTERM to the whole service, as systemd's stop sends,
    or the OOM killer), every worker reads as exited with 255, though it may still run: then
    its pid tells."""
    if p.is_alive():
        return True
    if p.exitcode != 255:
        return False
    if pid_runs(p.pid):
        return True
    try:  # an orphan that became ours (the supervisor as a container's pid 1): reap it
        os.waitpid(p.pid, os.WNOHANG)
    except ChildProcessError:
        pass
    return False


def signal_pid(pid: int, signum: int) -> None:
    try:
        os.kill(pid, signum)
    except (ProcessLookupError, PermissionError):
        pass


def stop_workers(procs: list, grace_s: float = 10.0) -> None:
    """SIGTERM to each worker still running, SIGKILL to its group after grace_s. By pid, not by
    the Process: one whose fork server is gone has an exit code already (255), and a Process
    signals or waits for no process it thinks has ended."""
    live = [p for p in procs if running(p)]
    for p in live:
        signal_pid(p.pid, signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    while any(running(p) for p in live) and time.monotonic() < deadline:
        time.sleep(0.05)
    for p in live:
        if running(p):
            signal_pid(p.pid, signal.SIGKILL)
        p.join(1.0)
        kill_group(p.pid)  # the game engines of a worker that did not close them


def worker_process(*args) -> None:
    """A worker process's target: worker_main's return code becomes the process's exit code (a
    Process drops its target's return value, and every worker would exit 0: "the run is over")."""
    from actor.worker import worker_main  # already loaded in the fork server (workers_context)

    raise SystemExit(worker_main(*args))


def workers_context():
    """Workers are forked from a server process that has imported the worker (torch, ViZDoom)
    once, before any socket, game or thread exists: a worker then starts in a fraction of a
    second and shares those pages, instead of paying 3-4 s of CPU to import them itself, each
    time it is started or restarted. The supervisor itself imports neither: it only starts and
    watches workers. Each worker makes its sockets and games, and seeds itself, after the fork."""
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(["actor.worker"])
    return ctx


def cpu_plan(workers: int, pin: str, cgroup_root: str = "/sys/fs/cgroup", container: bool | None = None,
             online: list | None = None) -> list:
    """Core for each worker: round-robin over the cores that are this process's own, or None
    for each (--pin-cpus none, or cores shared with other containers: common/cores.own_cores,
    which takes `container` and `online`)."""
    if pin == "none":
        return [None] * workers
    cores, why = own_cores(cgroup_root, container, online)
    if cores is None:
        log.info("not pinning the actors to cores: %s", why)
        return [None] * workers
    return [cores[i % len(cores)] for i in range(workers)]


def supervise(address: str, workers: int, seed: int | None = None, pin: str = "auto",
              log_level: str = "INFO", max_restarts: int = 1000, keys_dir: str | None = None,
              audit_dir: str | None = None, nice: int = 0, health: tuple | None = None,
              stale_s: float = 30.0, when_done: str = "exit") -> int:
    """health: (host, port) to serve /healthz, /readyz and /metrics on (actor/health.py), or
    None; when_done: "wait" stays up, not ready, once every worker was told the run is over,
    until a signal (then 0), for orchestrators that restart whatever exits."""
    ctx = workers_context()
    cpus = cpu_plan(workers, pin)
    stopping = stop_on_signals()
    heard = ctx.Array("d", workers, lock=False)  # when each worker last heard from the learner
    stats = ctx.Array("d", workers * actor_metrics.SLOT, lock=False)  # each worker's heartbeat counters (/metrics)

    def start(i: int):
        s = None if seed is None else seed + 1000 * (i + 1)
        heard[i] = 0.0
        actor_metrics.write_slot(stats, i, {})  # a new process counts from 0
        if i in started:
            again[i] += 1
        p = ctx.Process(target=worker_process, name=f"actor{i}", daemon=False,
                        args=(address, i, s, cpus[i], log_level, keys_dir, audit_dir, nice, heard, stats))
        p.start()
        started[i] = time.monotonic()
        return p

    started: dict = {}
    again = {i: 0 for i in range(workers)}  # every start after a worker's first (/metrics)
    procs = {i: start(i) for i in range(workers)}
    restarts = {i: 0 for i in range(workers)}  # in a row (max_restarts)
    done: set = set()
    gave_up: set = set()  # workers not restarted for a reason of their own: the supervisor exits 1
    probes = None
    if health is not None:
        probes = SupervisorHealth(*health, heard, started, stale_s, stats, again)
        probes.start()
        log.info("actor health on http://%s:%d/healthz, /readyz and /metrics", *health)
    log.info("started %d actor processes for %s (cores %s)", workers, address, cpus)
    while not stopping and len(done) < workers:
        time.sleep(0.2)
        if stopping:  # a signal during the sleep: the workers are stopping too, not dying
            break
        if probes is not None:
            probes.turned, probes.running = time.monotonic(), [i for i in procs if i not in done]
        for i, p in list(procs.items()):
            if i in done or running(p):
                continue
            kill_group(p.pid)
            if p.exitcode == 0:
                done.add(i)
                continue
            if p.exitcode == NEW_RUN_EXIT:  # the learner serves a new run: start afresh at once
                log.info("actor %d restarts for the learner's new run", i)
                procs[i] = start(i)
                continue
            if p.exitcode == CONFIG_EXIT:  # the learner's settings do not fit: restarting will not help
                log.error("actor %d cannot run with this learner's configuration; not restarting", i)
                done.add(i)
                gave_up.add(i)
                continue
            if time.monotonic() - started[i] > HEALTHY_S:
                restarts[i] = 0
            restarts[i] += 1
            if restarts[i] > max_restarts:
                log.error("actor %d died %d times in a row; giving up on it", i, restarts[i])
                done.add(i)
                gave_up.add(i)
                continue
            why = ("its game library stayed blocked" if p.exitcode == WEDGED_EXIT
                   else "ended (its exit code was lost with the fork server)" if p.exitcode == 255
                   else f"exited with {p.exitcode}")
            log.warning("actor %d %s; restarting (%d)", i, why, restarts[i])
            time.sleep(min(5.0, 0.2 * (restarts[i] - 1)))
            procs[i] = start(i)
    if when_done == "wait" and not stopping and not gave_up:
        log.info("the run is over: waiting until stopped (--when-done wait)")
        if probes is not None:
            probes.over, probes.running = True, []
        while not stopping:
            time.sleep(0.5)
            if probes is not None:
                probes.turned = time.monotonic()
        if probes is not None:
            probes.stop()
        return 0
    if probes is not None:
        probes.stop()
    stop_workers([p for i, p in procs.items() if i not in done])  # the done ones' groups were killed when seen
    if stopping:  # stopped, not done: an orchestrator must not count this as the run's end (a Job would
        return 128 + (stopping.signum or signal.SIGTERM)  # start no pod more once one succeeded)
    return 1 if gave_up else 0
