"""The actor supervisor's health, for probes (`doomfleet actor --health-port`):

- `/healthz`: 200 while the supervisor's loop turns (it restarts workers that die); a liveness
  probe restarts a supervisor that hangs.
- `/readyz`: 200 while every running worker has heard from its learner within `stale_s`, else
  503. Each worker notes, in one shared slot, when it last decoded a message from the learner
  (a welcome, a status reply to its heartbeat, weights): a worker whose key the learner does not
  list, or that was given the wrong learner, never hears anything, and a learner that went away
  leaves every slot stale. The body says, worker by worker, which and for how long.

- `/metrics`: Prometheus text of each worker's own counters and the supervisor's
  (common/actor_metrics.py; docs/metrics.md, `actor/`).

Readiness is what an operator looks at (`kubectl get pods`, compose's `healthy`); it never
restarts an actor: waiting for a learner that is away is what an actor should do.
"""
from __future__ import annotations

import time

from common import actor_metrics
from common.health import TEXT, Endpoint

LOOP_STALL_S = 30.0  # the supervisor's loop turns every 0.2 s; this long without a turn is a hang


def readiness(now: float, heard: list, started: dict, running: list, stale_s: float) -> tuple[bool, str]:
    """(ready, one line per running worker). heard[i]: when worker i last heard from the learner
    (time.monotonic(); 0 = never since it started); started[i]: when it started."""
    if not running:
        return False, "no actor is running\n"
    ok, lines = True, []
    for i in running:
        if heard[i] <= 0:
            ok = False
            lines.append(f"actor {i}: no word from the learner in the {now - started[i]:.0f} s since it started: is "
                         f"the learner up at this address, and does it list this actor's key? (its log says more)")
        elif now - heard[i] > stale_s:
            ok = False
            lines.append(f"actor {i}: no word from the learner for {now - heard[i]:.0f} s (it waits for the learner)")
        else:
            lines.append(f"actor {i}: heard from the learner {now - heard[i]:.1f} s ago")
    return ok, "\n".join(lines) + "\n"


class SupervisorHealth:
    """The supervisor sets `turned` each turn of its loop and `running` to the workers it runs;
    the workers write `heard` (a shared array) themselves."""

    def __init__(self, host: str, port: int, heard, started: dict, stale_s: float, stats=None, restarts=None):
        """stats: the workers' shared counters (common/actor_metrics.py); restarts: {worker: its
        starts after the first}."""
        self.heard, self.started, self.stale_s = heard, started, stale_s
        self.stats, self.restarts = stats, restarts if restarts is not None else {}
        self.running: list = []
        self.over = False  # the run is over and the supervisor waits to be stopped (--when-done wait)
        self._registry = None  # /metrics' (made at its first scrape: the supervisor imports prometheus_client then)
        self.turned = time.monotonic()
        self._endpoint = Endpoint(host, port, {"/healthz": self._live, "/readyz": self._ready,
                                               "/metrics": self._metrics}, "--health-port")

    def _live(self):
        if time.monotonic() - self.turned < LOOP_STALL_S:
            return 200, b"ok\n", TEXT
        return 503, b"the actor supervisor's loop has stalled\n", TEXT

    def _ready(self):
        if self.over:
            return 503, b"the run is over: this actor waits to be stopped (--when-done wait)\n", TEXT
        ok, body = readiness(time.monotonic(), list(self.heard), dict(self.started), list(self.running), self.stale_s)
        return 200 if ok else 503, body.encode(), TEXT

    def collect(self):  # the registry's collector protocol (/metrics)
        stats = self.stats if self.stats is not None else []
        return actor_metrics.families(stats, list(self.running) if stats else [], dict(self.restarts),
                                      list(self.heard), time.monotonic())

    def _metrics(self):
        from prometheus_client import CollectorRegistry, generate_latest
        from prometheus_client.exposition import CONTENT_TYPE_LATEST

        if self._registry is None:
            self._registry = CollectorRegistry(auto_describe=False)
            self._registry.register(self)
        return 200, generate_latest(self._registry), CONTENT_TYPE_LATEST

    def start(self) -> None:
        self._endpoint.start()

    def stop(self) -> None:
        self._endpoint.stop()
