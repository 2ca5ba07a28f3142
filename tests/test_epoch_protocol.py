"""The thesis's protocol end to end: epochs, an evaluation after each with frozen weights in a
process of its own, the epoch rows in every format, the random baseline, and the report."""
import csv
import glob
import json
import os
import signal
import subprocess
import sys

import pytest
from conftest import run_cmd

pytestmark = pytest.mark.slow

BASIC = ["--env.scenario", "basic", "--env.max_episode_frames", "0", "--env.frame_skip", "4",
         "--run.progress_interval_s", "0.5"]


def read_jsonl(path):
    with open(path) as fh:
        return [json.loads(line) for line in fh]


def test_each_epoch_is_evaluated_apart_from_training_and_recorded(tmp_path, base_port):
    r = run_cmd([sys.executable, "-m", "doomfleet.cli", "train", *BASIC, "--run.epochs", "2",
                 "--run.epoch_observations", "300", "--run.eval_observations", "60", "--dqn.learning_starts", "100",
                 "--dqn.batch_size", "16", "--dqn.replay_ratio", "0.25", "--workers", "2",
                 "--run.keep_checkpoints", "1", "--run.run_root", str(tmp_path), "--service.port", str(base_port)],
                timeout=400)
    assert r.returncode == 0, r.stderr[-3000:]
    (run_dir,) = glob.glob(str(tmp_path / "basic__dqn__*"))
    epochs = read_jsonl(os.path.join(run_dir, "epochs.jsonl"))
    assert [e["epoch"] for e in epochs] == [1, 2]
    for k, e in enumerate(epochs, 1):
        assert 300 * k <= e["observations"] < 300 * k + 2 * 8 * 2  # ends within a chunk or two per actor
        assert e["frames"] >= 6 * e["observations"]
        assert e["eval/observations"] == 60 and e["eval/episodes"] >= 2  # basic: 12 steps per episode
        assert e["train/episodes"] > 0 and e["train/score_mean"] is not None
        assert abs(sum(e[f"eval/action_{a}"] for a in ("MOVE_LEFT", "MOVE_RIGHT", "ATTACK")) - 1) < 1e-9
        # the epoch's own checkpoint, kept although only 1 periodic checkpoint is
        assert os.path.isfile(os.path.join(run_dir, "checkpoints", f"epoch_{k:04d}.pt"))
        detail = json.load(open(os.path.join(run_dir, "epochs", f"epoch_{k:04d}.eval.json")))
        assert detail["checkpoint"].endswith(f"epoch_{k:04d}.pt") and detail["algo"] == "dqn"
        assert sum(ep["steps"] for ep in detail["episodes"]) <= 60
    # evaluation observations never reached the learner: its count is training's alone
    last = read_jsonl(os.path.join(run_dir, "metrics.jsonl"))[-1]
    assert 600 <= last["run/observations"] < 600 + 2 * 8 * 2
    assert last["run/epoch"] == 2
    with open(os.path.join(run_dir, "epochs.csv"), newline="") as fh:
        table = list(csv.DictReader(fh))
    assert [int(t["epoch"]) for t in table] == [1, 2]
    assert {"observations", "frames", "train/score_mean", "eval/score_mean", "eval/kills_mean",
            "eval/deaths_mean", "eval/length_mean", "eval/raw_score_mean", "eval/stuck_fraction"} <= set(table[0])
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(os.path.join(run_dir, "tb"))
    acc.Reload()
    tags = acc.Tags()["scalars"]
    assert {"eval/score_mean", "charts/frames_per_s", "losses/td_loss"} <= set(tags), tags
    assert len(acc.Scalars("eval/score_mean")) == 2
    assert "epoch 1/2 ended at" in r.stderr and "frames)" in r.stderr  # both counts in the log


def test_random_baseline_runs_the_same_protocol_and_reports_beside_a_run(tmp_path):
    r = run_cmd([sys.executable, "-m", "doomfleet.cli", "train", *BASIC, "--run.algo", "random",
                 "--run.epochs", "2", "--run.eval_observations", "40", "--run.run_root", str(tmp_path)], timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    (run_dir,) = glob.glob(str(tmp_path / "basic__random__*"))
    epochs = read_jsonl(os.path.join(run_dir, "epochs.jsonl"))
    assert [e["epoch"] for e in epochs] == [1, 2]
    assert all(e["eval/observations"] == 40 and e["train/episodes"] == 0 for e in epochs)
    assert not os.path.exists(os.path.join(run_dir, "checkpoints", "latest.json"))  # nothing trained
    out = tmp_path / "report.png"
    rep = run_cmd([sys.executable, "-m", "doomfleet.cli", "report", run_dir, "--out", str(out)], timeout=120)
    assert rep.returncode == 0, rep.stderr
    assert out.stat().st_size > 10_000 and "random on basic (seed 1)" in rep.stdout


def test_an_evaluation_interrupted_by_a_stop_runs_again_on_resume(tmp_path, base_port):
    cmd = [sys.executable, "-m", "doomfleet.cli", "train", *BASIC, "--run.epochs", "1",
           "--run.epoch_observations", "150", "--run.eval_observations", "20000", "--dqn.learning_starts", "50",
           "--dqn.batch_size", "8", "--workers", "1", "--run.run_root", str(tmp_path),
           "--service.port", str(base_port)]
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        for line in p.stderr:
            if "evaluating on 20000 observations" in line:
                break
        p.send_signal(signal.SIGINT)  # during the (long) evaluation
        p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    (run_dir,) = glob.glob(str(tmp_path / "basic__dqn__*"))
    assert not os.path.exists(os.path.join(run_dir, "epochs.jsonl"))  # no row without its evaluation
    assert not os.path.exists(os.path.join(run_dir, "epochs", "epoch_0001.eval.json"))
    left = subprocess.run(["pgrep", "-f", f"doomfleet evaluate .*{run_dir}"], capture_output=True, text=True).stdout
    assert not left.split()  # the evaluator was stopped with the learner
    r = run_cmd([sys.executable, "-m", "doomfleet.cli", "train", "--resume", run_dir, "--run.eval_observations", "40",
                 "--service.port", str(base_port)], timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    (row,) = read_jsonl(os.path.join(run_dir, "epochs.jsonl"))
    assert row["epoch"] == 1 and row["eval/observations"] == 40 and 150 <= row["observations"] < 150 + 16
