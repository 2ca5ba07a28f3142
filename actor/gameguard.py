"""Keeps an actor's game alive: a game engine that crashes raises one of GAME_ERRORS, and one
that hangs inside a step is killed by a watchdog after `timeout_s`, which turns the hang into
the same error. The actor then starts a new game and carries on (its running episode is lost,
as if the actor had been killed)."""
from __future__ import annotations

import logging
import os
import signal
import threading
import time

import vizdoom as vzd

log = logging.getLogger("actor")

GAME_ERRORS = (vzd.ViZDoomUnexpectedExitException, vzd.ViZDoomErrorException, vzd.ViZDoomIsNotRunningException,
               vzd.SharedMemoryException, vzd.MessageQueueException)


def engine_pids(parent: int | None = None) -> list:
    """Pids of the ViZDoom engine processes this process started (Linux /proc)."""
    parent = parent or os.getpid()
    pids = []
    try:
        for task in os.listdir(f"/proc/{parent}/task"):
            with open(f"/proc/{parent}/task/{task}/children") as fh:
                pids += [int(p) for p in fh.read().split()]
    except OSError:
        return []
    out = []
    for pid in pids:
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as fh:
                if b"vizdoom" in fh.read().split(b"\0")[0]:
                    out.append(pid)
        except OSError:
            pass
    return out


class Watchdog:
    """`with watchdog:` around each call into the game; a call that outlasts `timeout_s` gets
    the engine SIGKILLed from a background thread."""

    def __init__(self, timeout_s: float):
        self.timeout_s = timeout_s
        self.killed = 0
        self._since = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="game-watchdog", daemon=True)
        if timeout_s > 0:
            self._thread.start()

    def __enter__(self):
        self._since = time.monotonic()
        return self

    def __exit__(self, *exc):
        self._since = None

    def _watch(self) -> None:
        while not self._stop.wait(min(1.0, self.timeout_s / 4)):
            since = self._since
            if since is not None and time.monotonic() - since > self.timeout_s:
                pids = engine_pids()
                log.error("the game has not returned from a step for %.0f s; killing its engine (pids %s)",
                          time.monotonic() - since, pids)
                for pid in pids:
                    try:
                        os.kill(pid, signal.SIGKILL)
                    except OSError:
                        pass
                self.killed += 1
                self._since = None

    def close(self) -> None:
        self._stop.set()
