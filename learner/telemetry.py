"""The learner's metrics for Prometheus and its health, on one HTTP port
(`--service.metrics_port`; 0: none).

- `/metrics`: the figures of the newest metrics row (the same as metrics.jsonl and
  TensorBoard), named, typed and described by their declarations (common/metric_names.py,
  docs/metrics.md): running totals as counters (`*_total`), the rest as gauges, seconds as
  `*_seconds`, a figure per tag (rejections by reason) as one labelled metric.
- `/healthz`: 200 while the learner's loop is turning (it turned within `stall_s`), else 503.
  A liveness probe restarts a learner that hangs.
- `/readyz`: 200 once the sockets are bound and the first weights are out (actors can join),
  until the learner stops; else 503. A readiness probe routes actors and clients only to it.

prometheus_client's own HTTP server answers 200 on every path, so health could not mean
anything there: all three paths are served by common/health.py.
"""
from __future__ import annotations

import logging
import time

from prometheus_client import CollectorRegistry, generate_latest

from common.health import TEXT, Endpoint
from common.metric_names import Catalogue

log = logging.getLogger("learner")


def families(row: dict, cat: Catalogue) -> list:
    """Prometheus metric families of one metrics row, named and typed by the metrics' declarations
    (common/metric_names.py); values that are not numbers are left out, and so is a key that no
    declaration names (a test keeps every key the learner writes declared)."""
    out: dict = {}
    for key, value in row.items():
        if type(value) not in (int, float):
            continue
        m, tag = cat.of(key)
        if m is None:
            continue
        family = out.get(m.name)
        if family is None:
            family = out[m.name] = m.prometheus_family()
        family.add_metric([tag] if m.tag else [], value)
    return list(out.values())


class Telemetry:
    """The HTTP endpoint of one learner: its loop sets `last_beat` as it turns and `ready`, and
    hands over each metrics row with `publish(row)`."""

    def __init__(self, host: str, port: int, catalogue: Catalogue, stall_s: float = 60.0):
        self.host, self.port, self.stall_s, self.catalogue = host, port, stall_s, catalogue
        self.row: dict = {}
        self.ready = False
        self.last_beat = time.monotonic()
        self.registry = CollectorRegistry(auto_describe=False)
        self.registry.register(self)
        self._endpoint = None

    def collect(self):  # the registry's collector protocol
        return families(self.row, self.catalogue)

    def publish(self, row: dict) -> None:
        self.row = dict(row)

    def healthy(self) -> bool:
        return time.monotonic() - self.last_beat < self.stall_s

    def start(self) -> None:
        def metrics():
            return 200, generate_latest(self.registry), "text/plain; version=0.0.4; charset=utf-8"

        def health():
            ok = self.healthy()
            return (200, b"ok\n", TEXT) if ok else (503, b"the learner's loop has stalled\n", TEXT)

        def ready():
            ok = self.ready and self.healthy()
            return (200, b"ready\n", TEXT) if ok else (503, b"not serving actors\n", TEXT)

        self._endpoint = Endpoint(self.host, self.port, {"/metrics": metrics, "/healthz": health, "/readyz": ready},
                                  "--service.metrics_port")
        self._endpoint.start()
        log.info("metrics on http://%s:%d/metrics, health on /healthz and /readyz", self.host, self.port)

    def stop(self) -> None:
        self.ready = False
        if self._endpoint is not None:
            self._endpoint.stop()
