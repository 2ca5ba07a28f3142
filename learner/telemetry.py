"""The learner's metrics for Prometheus and its health, on one HTTP port
(`--service.metrics_port`; 0: none).

- `/metrics`: the figures of the newest metrics row (the same as metrics.jsonl and
  TensorBoard), with Prometheus types and units: running totals as counters (`*_total`),
  the rest as gauges, seconds as `*_seconds`, rejections by reason as one labelled counter.
- `/healthz`: 200 while the learner's loop is turning (it turned within `stall_s`), else 503.
  A liveness probe restarts a learner that hangs.
- `/readyz`: 200 once the sockets are bound and the first weights are out (actors can join),
  until the learner stops; else 503. A readiness probe routes actors and clients only to it.

prometheus_client's own HTTP server answers 200 on every path, so health could not mean
anything there: all three paths are served by common/health.py.
"""
from __future__ import annotations

import logging
import re
import time

from prometheus_client import CollectorRegistry, generate_latest
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily

from common.health import TEXT, Endpoint

log = logging.getLogger("learner")

PREFIX = "doomfleet_"
# metrics-row key -> (Prometheus name without prefix, type, help); the rest are gauges named
# after their key.
KNOWN = {
    "time/elapsed_s": ("run_elapsed_seconds", "gauge", "wall-clock seconds the run has trained, across restarts"),
    "charts/frames": ("frames", "counter", "game frames the actors played (the thesis's time steps)"),
    "charts/observations": ("observations", "counter", "agent steps received as experience"),
    "charts/updates": ("updates", "counter", "gradient updates applied"),
    "charts/episodes": ("episodes", "counter", "episodes finished by the actors"),
    "charts/rejected": ("rejected_messages", "counter", "messages rejected, all reasons"),
    "charts/wire_bytes": ("experience_bytes", "counter", "bytes of experience messages read"),
    "charts/checkpoint_failures": ("checkpoint_failures", "counter", "checkpoints that could not be written"),
    "charts/game_restarts": ("game_restarts", "counter", "games the live actors restarted"),
    "policy/answered": ("policy_observations_answered", "counter", "observations the policy service answered"),
    "policy/rejected": ("policy_rejected_requests", "counter", "policy requests rejected"),
    "actors/blocked_s": ("actors_blocked_seconds", "counter", "seconds the live actors waited for credit"),
    "actors/dropped": ("actors_dropped_messages", "counter", "messages the live actors dropped"),
    "actors/rejected": ("actors_rejected_messages", "counter", "learner messages the live actors rejected"),
    "charts/frames_per_s": ("frames_per_second", "gauge", "game frames per second, lately"),
    "charts/updates_per_s": ("updates_per_second", "gauge", "updates per second, lately"),
    "charts/actors": ("actors", "gauge", "actors heard from within --service.actor_timeout_s"),
    "charts/epsilon": ("epsilon", "gauge", "the exploration rate of the global schedule"),
    "charts/weights_version": ("weights_version", "gauge", "the newest weights version published"),
    "charts/score_mean": ("score_mean", "gauge", "mean normalized score of recent training episodes"),
    "charts/raw_score_mean": ("raw_score_mean", "gauge", "mean raw ViZDoom score of recent training episodes"),
}
_NAME = re.compile(r"[^a-zA-Z0-9_]")


def families(row: dict) -> list:
    """Prometheus metric families of one metrics row; values that are not numbers are left out."""
    out, rejected = [], CounterMetricFamily(PREFIX + "rejected_by_reason", "messages rejected, by reason tag "
                                            "(protos/PROTOCOL.md)", labels=["reason"])
    losses = GaugeMetricFamily(PREFIX + "loss", "the newest update's loss terms, per step", labels=["term"])
    for key, value in row.items():
        if type(value) not in (int, float):
            continue
        if key.startswith("rejected/"):
            rejected.add_metric([key.split("/", 1)[1]], value)
        elif key.startswith("losses/"):
            losses.add_metric([key.split("/", 1)[1]], value)
        else:
            name, kind, help_ = KNOWN.get(key) or (_gauge_name(key), "gauge", f"metrics row {key}")
            family = (CounterMetricFamily if kind == "counter" else GaugeMetricFamily)(PREFIX + name, help_)
            family.add_metric([], value)
            out.append(family)
    return out + [rejected, losses]


def _gauge_name(key: str) -> str:
    name = _NAME.sub("_", key.replace("charts/", "").replace("/", "_"))
    return name[:-2] + "_seconds" if name.endswith("_s") else name


class Telemetry:
    """The HTTP endpoint of one learner: its loop sets `last_beat` as it turns and `ready`, and
    hands over each metrics row with `publish(row)`."""

    def __init__(self, host: str, port: int, stall_s: float = 60.0):
        self.host, self.port, self.stall_s = host, port, stall_s
        self.row: dict = {}
        self.ready = False
        self.last_beat = time.monotonic()
        self.registry = CollectorRegistry(auto_describe=False)
        self.registry.register(self)
        self._endpoint = None

    def collect(self):  # the registry's collector protocol
        return families(self.row)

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
