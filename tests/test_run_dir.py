"""`--run-dir`: a learner rescheduled onto the same volume carries its run on by itself: the
first start creates the run there, a later one resumes it."""
import os
import signal
import subprocess
import sys

import pytest
from conftest import wait_until
from procs import metrics_rows

pytestmark = pytest.mark.slow


def start_and_stop(run_dir: str, port: int, log: str) -> str:
    with open(log, "w") as fh:
        p = subprocess.Popen([sys.executable, "-m", "learner", "--run-dir", run_dir, "--env.scenario", "basic",
                              "--service.port", str(port), "--run.progress_interval_s", "0.5"],
                             stdout=fh, stderr=subprocess.STDOUT)
    wait_until(lambda: "listening on" in open(log).read(), 60, "the learner to listen")
    n = len(metrics_rows(run_dir))
    wait_until(lambda: len(metrics_rows(run_dir)) > n, 30, "a metrics row: the learner's loop running")
    p.send_signal(signal.SIGTERM)  # what Kubernetes sends a pod it reschedules
    p.wait(60)
    out = open(log).read()
    assert p.returncode == 0, out[-3000:]
    return out


def test_a_learner_started_on_its_volume_resumes_the_run_it_finds_or_starts_one(tmp_path, base_port):
    run_dir = str(tmp_path / "volume" / "run")
    first = start_and_stop(run_dir, base_port, str(tmp_path / "first.log"))
    assert "resumed" not in first
    assert os.path.isfile(os.path.join(run_dir, "checkpoints", "latest.json"))  # the final checkpoint
    second = start_and_stop(run_dir, base_port, str(tmp_path / "second.log"))
    assert "resumed" in second, second[-3000:]
    assert os.listdir(tmp_path / "volume") == ["run"]  # no second run directory
