"""What an actor worker process does to itself before it plays: a lower priority for itself and
its game engines (--nice), and a stop when its supervisor is gone (actor/supervisor.py)."""
from __future__ import annotations

import logging
import os
import signal
import threading
import time
from multiprocessing import connection, parent_process

log = logging.getLogger("actor")


def lower_priority(nice: int) -> None:
    """Yield the CPU to processes of normal priority: this process's niceness, which the game
    engines (our children) inherit, and, where the kernel groups processes by session
    (sched_autogroup), our session's (each worker has a session of its own), since niceness
    counts only within a session there."""
    os.nice(nice)
    if os.getsid(0) != os.getpid():
        return  # a session we share with others (a shell's): leave its priority alone
    for _ in range(20):
        try:
            with open("/proc/self/autogroup", "w") as fh:
                fh.write(str(nice))
            return
        except BlockingIOError:  # the kernel takes one change every 0.1 s from an unprivileged user
            time.sleep(0.1)
        except OSError:
            return  # no autogroups here: the niceness alone does it
    log.warning("could not lower this session's priority (/proc/self/autogroup); the niceness alone applies")


def stop_when_orphaned() -> None:
    """Stop this worker as SIGTERM would once its supervisor is gone: one killed outright sends
    no signal, and a worker left playing beside a supervisor started again would double the
    host's actors. The supervisor holds the far end of a pipe whose end is this process's
    parent sentinel (through the fork server too): it reads as closed when the supervisor exits."""
    parent = parent_process()
    if parent is None:  # not started by a supervisor
        return

    def watch():
        connection.wait([parent.sentinel])
        log.warning("the actor supervisor is gone: stopping")
        os.kill(os.getpid(), signal.SIGTERM)

    threading.Thread(target=watch, name="supervisor-watch", daemon=True).start()
