"""Stopping on SIGINT and SIGTERM: every long-running command sets a flag and winds down at its
own pace (a final checkpoint, engines closed) instead of dying mid-write."""
from __future__ import annotations

import signal
from typing import Callable


class StopFlag:
    """False until SIGINT or SIGTERM arrives (or `set()` is called); then true, and the
    callback, if any, has run. Use it as `while not stop:` or as a `should_stop` callable."""

    def __init__(self, on_stop: Callable[[], None] | None = None):
        self.is_set = False
        self.signum: int | None = None
        self._on_stop = on_stop

    def set(self, signum: int | None = None) -> None:
        self.is_set, self.signum = True, signum
        if self._on_stop is not None:
            self._on_stop()

    def __bool__(self) -> bool:
        return self.is_set

    def __call__(self) -> bool:
        return self.is_set


def stop_on_signals(on_stop: Callable[[], None] | None = None) -> StopFlag:
    """A StopFlag set by SIGINT and SIGTERM (call from the main thread)."""
    flag = StopFlag(on_stop)
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda signum, frame: flag.set(signum))
    return flag


PR_SET_PDEATHSIG = 1


def _prctl():
    """libc's prctl, looked up here, in the parent: a child between fork and exec must not load
    libraries (another thread may hold the loader's lock)."""
    import ctypes
    import sys

    return ctypes.CDLL(None, use_errno=True).prctl if sys.platform.startswith("linux") else None


_PRCTL = _prctl()


def die_with_parent(signum: int = signal.SIGTERM) -> None:
    """For a child's preexec_fn (Linux): `signum` reaches it when the process that started it
    dies, even killed outright, so a child never runs on alone (actors waiting for a learner
    that is gone, a trial training beside its successor). Elsewhere it does nothing."""
    if _PRCTL is not None:
        _PRCTL(PR_SET_PDEATHSIG, signum)
