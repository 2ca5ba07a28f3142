"""One background thread for slow writes (checkpoints with a replay snapshot): the learner's
loop hands over a copy of what to write and goes on serving actors. One write at a time."""
from __future__ import annotations

import logging
import threading

log = logging.getLogger("learner")


class BackgroundWriter:
    def __init__(self):
        self._thread: threading.Thread | None = None
        self.failures = 0

    @property
    def busy(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def wait(self) -> None:
        if self._thread is not None:
            self._thread.join()
            self._thread = None

    def submit(self, what: str, write) -> None:
        """Run write() in the background, after any write still running."""
        self.wait()

        def run():
            try:
                write()
            except Exception as e:  # noqa: BLE001 - disk full, permissions: report, keep training
                self.failures += 1
                log.error("%s failed (%s: %s); training goes on and the next one is tried at its time",
                          what, type(e).__name__, str(e)[:300])

        self._thread = threading.Thread(target=run, name="checkpoint-writer", daemon=False)
        self._thread.start()
