"""The learner's Prometheus metrics and health endpoints, on a real learner over HTTP."""
import threading
import urllib.error
import urllib.request

import pytest
from conftest import wait_until

from common.config import Config
from learner.cli import compose
from learner.catalogue import catalogue
from learner.telemetry import families
from protos.experience import ObsSpec


def get(url: str) -> tuple:
    try:
        with urllib.request.urlopen(url, timeout=5) as r:
            return r.status, r.read().decode()
    except urllib.error.HTTPError as e:
        return e.code, e.read().decode()
    except urllib.error.URLError:  # not listening (yet)
        return 0, ""


def test_rows_become_typed_families_with_units():
    row = {"run/frames": 120, "actors/live": 2, "actors/blocked_s": 1.5, "offpolicy/lag_p90": 1.0,
           "wire/rejected/bad_shape": 3, "wire/rejected/wrong_peer": 1, "losses/td_loss": 0.25,
           "charts/score_mean": None, "not/declared": 1}
    by_name = {f.name: f for f in families(row, catalogue())}
    assert by_name["doomfleet_run_frames"].type == "counter"  # exposed as doomfleet_run_frames_total
    assert by_name["doomfleet_actors_live"].type == "gauge"
    assert by_name["doomfleet_actors_blocked_seconds"].type == "counter"
    assert by_name["doomfleet_offpolicy_lag_p90"].type == "gauge"
    assert sorted((s.labels["reason"], s.value) for s in by_name["doomfleet_wire_rejected_by_reason"].samples) == \
        [("bad_shape", 3), ("wrong_peer", 1)]  # one labelled metric
    assert by_name["doomfleet_losses_td_loss"].type == "gauge"
    assert "doomfleet_charts_score_mean" not in by_name  # no value yet: left out, not 0
    assert len(by_name) == 6  # a key nothing declares is not served


@pytest.fixture
def learner(tmp_path, base_port):
    cfg = Config()
    cfg.env.scenario = "basic"
    cfg.service.port, cfg.service.metrics_port = base_port, base_port + 4
    cfg.service.policy_service = False
    cfg.run.progress_interval_s = 0.2
    cfg.run.total_observations = 10**9
    run_dir = tmp_path / "run"
    (run_dir / "checkpoints").mkdir(parents=True)
    ln = compose(cfg, str(run_dir), ObsSpec(60, 80, 6, 6, 3), ["MOVE_LEFT", "MOVE_RIGHT", "ATTACK"])
    t = threading.Thread(target=ln.run, daemon=True)
    t.start()
    yield ln, f"http://127.0.0.1:{base_port + 4}"
    ln.stopping = True
    t.join(15)


def test_metrics_health_and_readiness_mean_something(learner):
    ln, url = learner
    wait_until(lambda: get(url + "/readyz")[0] == 200, 20, "the learner to be ready")
    assert get(url + "/healthz") == (200, "ok\n")
    wait_until(lambda: "doomfleet_run_frames_total" in get(url + "/metrics")[1], 10, "a metrics row")
    text = get(url + "/metrics")[1]
    assert "# TYPE doomfleet_run_frames_total counter" in text and "# TYPE doomfleet_actors_live gauge" in text
    assert get(url + "/anything")[0] == 404  # not prometheus_client's 200 on every path
    # a loop that stops turning (a step that hangs) turns both probes red
    ln.telemetry.stall_s = 0.5
    hang = threading.Event()
    ln.trainer.train = lambda at: hang.wait(10) and False
    wait_until(lambda: get(url + "/healthz")[0] == 503, 5, "the liveness probe to fail")
    assert get(url + "/readyz")[0] == 503
    hang.set()
