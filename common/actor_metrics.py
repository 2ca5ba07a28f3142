"""What an actor supervisor serves at `/metrics` on its `--health-port` (actor/health.py): each
worker's own counters, which it also sends the learner in its heartbeat (frames, episodes, game
restarts, the time blocked on the learner's credit, control messages dropped while the learner
was away, messages refused, the policy version it acts with), and the supervisor's (worker
restarts, how long since each worker last heard from the learner). An autoscaler reads `credit_wait` here: actors that wait on
credit are more than the learner can take in; actors that never wait, fewer.

Each worker writes its slot of a shared array (`SLOT` figures, in `WORKER` order) at every
heartbeat; the supervisor renders the array. Declared as metric names (common/metric_names.py),
so docs/metrics.md lists them.
"""
from __future__ import annotations

from common.metric_names import Metric

# (figure, the heartbeat's key): a worker's slot, in this order
WORKER = (("frames", "frames"), ("episodes", "episodes"), ("game_restarts", "restarts"),
          ("credit_wait_s", "blocked_s"), ("messages_dropped", "dropped"), ("rejected", "rejected"),
          ("policy_version", "version"))
SLOT = len(WORKER)

METRICS = [
    Metric("actor/frames_<worker>", "game frames (tics) played by the worker", "counter"),
    Metric("actor/episodes_<worker>", "episodes the worker's games ended", "counter"),
    Metric("actor/game_restarts_<worker>", "games the worker replaced after a crash or a hang (actor/games.py)",
           "counter"),
    Metric("actor/credit_wait_s_<worker>", "seconds the worker waited for the learner's credit to send a chunk "
           "(a learner that cannot take in more)", "counter"),
    Metric("actor/messages_dropped_<worker>", "control messages (heartbeats) the worker dropped, not queued, while "
           "the learner was away", "counter"),
    Metric("actor/rejected_<worker>", "messages from the learner the worker refused (malformed or hostile)", "counter"),
    Metric("actor/policy_version_<worker>", "the weights version the worker acts with"),
    Metric("actor/heard_ago_s_<worker>", "seconds since the worker last heard from the learner (-1: not since it "
           "started)"),
    Metric("actor/worker_restarts_<worker>", "times the supervisor started the worker again after it exited "
           "or died", "counter"),
    Metric("actor/workers_running", "worker processes running now"),
]
BY_FIGURE = {m.stem.split("/", 1)[1]: m for m in METRICS}


def write_slot(stats, index: int, counters: dict) -> None:
    """A worker's heartbeat counters into its slot of the shared array."""
    base = index * SLOT
    for k, (_, key) in enumerate(WORKER):
        stats[base + k] = float(counters.get(key, 0) or 0)


def families(stats, running: list, restarts: dict, heard: list, now: float) -> list:
    """The metric families of the supervisor's state (prometheus_client's, for a collector)."""

    def family(figure: str):
        return BY_FIGURE[figure].prometheus_family()

    out = {figure: family(figure) for figure, _ in WORKER}
    for i in running:
        for k, (figure, _) in enumerate(WORKER):
            out[figure].add_metric([str(i)], stats[i * SLOT + k])
    ago, again = family("heard_ago_s"), family("worker_restarts")
    for i in running:
        ago.add_metric([str(i)], now - heard[i] if heard[i] > 0 else -1.0)
    for i, n in sorted(restarts.items()):
        again.add_metric([str(i)], float(n))
    live = family("workers_running")
    live.add_metric([], float(len(running)))
    return [*out.values(), ago, again, live]
