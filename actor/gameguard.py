"""Keeps an actor's game alive: a game engine that crashes raises one of GAME_ERRORS, and one
that hangs inside a step is killed by a watchdog after `timeout_s`, which turns the hang into
the same error. The actor then starts a new game and carries on (its running episode is lost,
as if the actor had been killed).

ViZDoom does not always notice an engine that died while stopped: the call into the game can
stay blocked for good. If it has not returned `timeout_s` (at least 5 s) after the kill, the
watchdog ends the actor process (exit code WEDGED_EXIT); the supervisor starts a fresh one,
which joins the learner anew. Actors keep nothing that this loses but the running episode."""
from __future__ import annotations

import logging
import os
import signal
import threading
import time

import vizdoom as vzd

from actor.exits import WEDGED_EXIT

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
    """`with watchdog.over(pids):` around each call into a game; a call that outlasts
    `timeout_s` gets that game's engine SIGKILLed from a background thread (no pids known:
    every engine this process started). An actor's other games are left alone."""

    def __init__(self, timeout_s: float, on_wedged=None, grace_s: float | None = None):
        self.timeout_s = timeout_s
        self.grace_s = max(5.0, timeout_s) if grace_s is None else grace_s
        self.killed = 0
        self.on_wedged = on_wedged or self._exit
        self._since = None
        self._pids = None  # the engine of the game being called, if known
        self._call = 0  # which call into the game is running
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="game-watchdog", daemon=True)
        if timeout_s > 0:
            self._thread.start()

    def over(self, pids) -> "Watchdog":
        """Guard the next call as a call into the game whose engine is `pids` (empty or None:
        every engine of this process)."""
        self._pids = pids or None  # no copy: this runs before every step of every game
        return self

    def __enter__(self):
        self._call += 1
        self._since = time.monotonic()
        return self

    def __exit__(self, *exc):
        self._since = None  # the pids stay until the next over(): read together with _since, never stale for it

    @staticmethod
    def _exit() -> None:
        log.error("the game library is still blocked after its engine was killed; restarting this actor process")
        logging.shutdown()
        os._exit(WEDGED_EXIT)

    def _watch(self) -> None:
        killed_call = killed_at = None
        while not self._stop.wait(min(1.0, self.timeout_s / 4)):
            if killed_call is not None:
                if self._since is None or self._call != killed_call:
                    killed_call = None  # the killed call returned (raised) and the actor went on
                elif time.monotonic() - killed_at > self.grace_s:
                    killed_call = None
                    self.on_wedged()
                continue
            since, pids = self._since, self._pids
            if since is not None and time.monotonic() - since > self.timeout_s:
                pids = pids or engine_pids()
                log.error("the game has not returned from a step for %.0f s; killing its engine (pids %s)",
                          time.monotonic() - since, pids)
                for pid in pids:
                    try:
                        os.kill(pid, signal.SIGKILL)
                    except OSError:
                        pass
                self.killed += 1
                killed_call, killed_at = self._call, time.monotonic()

    def close(self) -> None:
        self._stop.set()
