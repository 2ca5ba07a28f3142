"""The actor supervisor's processes as a service manager and the kernel treat them: a stop sent
to every process of the service at once (systemd's default), the fork server that starts the
workers killed on its own, and the supervisor killed outright. Real `python -m actor`
processes; no learner is needed (the workers wait for one at a port nobody listens on)."""
import os
import signal
import subprocess
import sys

from conftest import wait_until
from procs import actor_workers, children, cmdline

from actor.supervisor import pid_runs

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def start_supervisor(port: int, workers: int = 2):
    sup = subprocess.Popen([sys.executable, "-m", "actor", "--learner", f"tcp://127.0.0.1:{port}",
                            "--workers", str(workers), "--pin-cpus", "none"],
                           cwd=ROOT, stderr=subprocess.PIPE, text=True)
    wait_until(lambda: len(actor_workers(sup.pid)) == workers, 60, f"{workers} workers")
    return sup, actor_workers(sup.pid), fork_server(sup.pid)


def fork_server(pid: int) -> int:
    (server,) = [c for c in children(pid) if "forkserver" in cmdline(c) and pid_runs(c)]
    return server


def reads(pid: int) -> int:
    """How many read calls process pid has made so far (/proc/<pid>/io, syscr)."""
    with open(f"/proc/{pid}/io") as fh:
        return int(next(line for line in fh if line.startswith("syscr:")).split()[1])


def kill_all(pids) -> None:
    for p in pids:
        try:
            os.kill(p, signal.SIGKILL)
        except ProcessLookupError:
            pass


def test_a_stop_sent_to_every_process_at_once_restarts_no_worker(base_port):
    """systemd's `stop` (KillMode control-group) sends SIGTERM to the supervisor, its fork
    server and every worker together: the workers stop, and none is taken for dead and
    started again."""
    sup, workers, server = start_supervisor(base_port)
    try:
        for p in [sup.pid, server, *workers]:
            os.kill(p, signal.SIGTERM)
        err = sup.communicate(timeout=30)[1]
        assert sup.returncode == 128 + signal.SIGTERM, err
        assert "restarting" not in err, err
        wait_until(lambda: not any(pid_runs(p) for p in workers), 15, "the workers gone")
    finally:
        sup.kill()
        kill_all(workers)


def test_workers_outlive_their_fork_server_and_one_that_dies_later_is_started_again(base_port):
    """With the fork server gone, every worker's exit code reads 255 to the supervisor: the
    workers still running are watched by their pids, not killed and restarted; one that then
    dies is started again (through a new fork server), and a stop reaches all of them."""
    sup, workers, server = start_supervisor(base_port)
    new = []
    try:
        before = reads(sup.pid)
        os.kill(server, signal.SIGKILL)
        # While the fork server lives, a turn of the supervisor's loop reads nothing (each worker's
        # state comes from a poll of its sentinel); once it is gone, each worker reads as exited
        # with 255 and every turn looks its pid up (pid_runs: two reads of /proc/<pid>/stat). Ten
        # turns' worth of those reads: the supervisor has seen every worker orphaned ten times over.
        wait_until(lambda: reads(sup.pid) - before >= 10 * 2 * len(workers), 30,
                   "ten turns of the supervisor looking its orphaned workers up by pid")
        assert all(pid_runs(p) for p in workers) and actor_workers(sup.pid) == []  # no one restarted
        os.kill(workers[0], signal.SIGKILL)
        wait_until(lambda: len(actor_workers(sup.pid)) == 1, 60, "the killed worker started again")
        new = actor_workers(sup.pid)
        assert pid_runs(workers[1])
        sup.send_signal(signal.SIGTERM)  # the stop reaches the orphaned worker too, by its pid
        err = sup.communicate(timeout=30)[1]
        assert sup.returncode == 128 + signal.SIGTERM, err
        assert err.count("restarting") == 1 and "exit code was lost with the fork server" in err, err
        wait_until(lambda: not any(pid_runs(p) for p in [*workers, *new]), 15, "every worker gone")
    finally:
        sup.kill()
        kill_all([*workers, *new])


def test_the_workers_of_a_supervisor_killed_outright_stop(base_port):
    """SIGKILL reaches the supervisor alone: its workers see it gone and stop as if told to,
    so a supervisor started again (systemd's Restart=on-failure) does not double the actors."""
    sup, workers, server = start_supervisor(base_port)
    try:
        sup.kill()
        sup.wait()
        wait_until(lambda: not any(pid_runs(p) for p in [*workers, server]), 20,
                   "the workers and the fork server gone")
        assert "the actor supervisor is gone: stopping" in sup.stderr.read()
    finally:
        kill_all([*workers, server])
