"""`doomfleet serve RUN`: the newest checkpoint of a run, as the learner writes them. A run
directory (or its checkpoints folder) is waited for until its first checkpoint lands, then
looked at every few seconds; a newer checkpoint of the same network replaces the served
weights. A checkpoint that cannot be read (torn, damaged, removed by the learner's rotation)
or that holds another network is refused with its reason, counted, and the weights served
stay as they were: the next one is looked at again.
"""
from __future__ import annotations

import logging
import os
import time

from common.checkpoint import CheckpointError, latest_file, load_file, network_weights

log = logging.getLogger("policy")


def is_run_path(path: str) -> bool:
    """Whether `path` names a run (to wait for and follow) rather than one checkpoint file: a
    folder, or a path that does not exist yet and is not a file's name (*.pt)."""
    return os.path.isdir(path) or (not os.path.exists(path) and not path.endswith(".pt"))


def first_checkpoint(path: str, should_stop, say_every_s: float = 30.0, every_s: float = 1.0) -> str | None:
    """The run's latest checkpoint file once there is one (None if stopped first), saying on
    stderr every `say_every_s` what it waits for."""
    started = said = time.monotonic()
    while not should_stop():
        if os.path.isdir(path):  # (latest_file returns a path that is no folder as it is)
            try:
                return latest_file(path)
            except (CheckpointError, OSError):
                pass
        now = time.monotonic()
        if now - said >= say_every_s:
            where = path if os.path.isdir(path) else f"{path} (no such folder yet)"
            log.warning("waiting for the first checkpoint of %s (%.0f s so far)", where, now - started)
            said = now
        time.sleep(every_s)
    return None


class Follower:
    """Hands the server each newer checkpoint of a run (server.set_weights)."""

    def __init__(self, path: str, server, current_file: str, every_s: float):
        self.path, self.server, self.every_s = path, server, every_s
        self.current_file, self.last = current_file, time.monotonic()
        self.followed = self.refused = 0
        self._refused_file = None  # refused already: said once, not at every look

    def poll(self, now: float | None = None) -> bool:
        """Cheap between looks; True when new weights were handed in."""
        now = time.monotonic() if now is None else now
        if self.every_s <= 0 or now - self.last < self.every_s:
            return False
        self.last = now
        try:
            name = latest_file(self.path)
        except (CheckpointError, OSError):
            return False  # (latest.json mid-rotation or gone: looked at again next time)
        if name == self.current_file or name == self._refused_file:
            return False
        try:
            state = load_file(name)
            algo, net, weights = network_weights(state)
            if algo != self.server.algo or dict(net) != self.server.net:
                raise CheckpointError(f"it holds a {algo} network {net}, not the served {self.server.algo} {self.server.net}")
            version = int(state.get("counters", {}).get("version", 0))
        except (CheckpointError, ValueError, KeyError, TypeError) as e:
            self.refused += 1
            self._refused_file = name
            log.error("not serving %s: %s; the weights of %s stay", name, e, os.path.basename(self.current_file))
            return False
        self.server.set_weights(version, weights)
        self.current_file, self.followed = name, self.followed + 1
        log.info("serving %s (policy v%d)", os.path.basename(name), version)
        return True
