"""`doomfleet train --seeds N`: the same settings under N seeds, each an ordinary run directory,
then a report of the agent over its seeds; killed outright mid-way, the same command carries on,
skipping what finished. The runs are the random-policy baseline on tiny evaluations: what is
under test is the axis of seeds, not learning."""
import json
import os
import signal
import subprocess
import sys

import pytest
from conftest import run_cmd, text_of, wait_until

pytestmark = pytest.mark.slow


def test_seeds_run_one_after_another_carry_on_after_a_kill_and_are_reported_as_one_agent(tmp_path):
    parent = tmp_path / "study"
    cmd = [sys.executable, "-m", "doomfleet.cli", "train", "--env.scenario", "basic", "--run.algo", "random",
           "--run.epochs", "2", "--run.eval_observations", "40", "--run.run_root", str(tmp_path / "runs"),
           "--seeds", "2", "--run.seed", "5", "--run-dir", str(parent)]
    log = tmp_path / "first.log"
    with open(log, "w") as out:
        first = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, start_new_session=True,
                                 env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:  # killed outright, it and its run, once seed 5 finished and seed 6 began
        wait_until(lambda: "seed 6 (2 of 2)" in text_of(log), 120, "the second seed's run to begin")
    finally:
        os.killpg(first.pid, signal.SIGKILL)
        first.wait(30)
    assert json.loads((parent / "seeds.json").read_text())["seeds"] == [5, 6]
    again = run_cmd(cmd, timeout=180)
    assert again.returncode == 0, again.stderr[-3000:]
    assert "seed 5 (1 of 2): finished before" in again.stderr and "seed 6 (2 of 2): " in again.stderr
    for seed in (5, 6):  # each an ordinary run directory, of its own seed, with both epochs evaluated
        run = parent / f"seed{seed}"
        assert json.loads((run / "config.json").read_text())["run"]["seed"] == seed
        rows = [json.loads(line) for line in (run / "epochs.jsonl").read_text().splitlines() if line.strip()]
        assert sorted({r["epoch"] for r in rows if "eval/score_mean" in r}) == [1, 2]
    report = (parent / "report.md").read_text()
    assert "| random on basic (seeds 5, 6) | 2 | 2 |" in report and "stratified-bootstrap" in report
    assert (parent / "report.png").read_bytes()[:4] == b"\x89PNG"
    other = run_cmd([*cmd[:-4], "--seeds", "3", "--run.seed", "5", "--run-dir", str(parent)], timeout=60)
    assert other.returncode == 2 and "holds the runs of seeds [5, 6], not [5, 6, 7]" in other.stderr
