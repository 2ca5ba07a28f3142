"""DQN on ViZDoom's `basic` through the whole system (learner, 2 actor processes, sockets),
then the final checkpoint evaluated against a uniformly random policy on the same seeds.

    python tests/bench/learn_basic.py --observations 6000

Settings that differ from the thesis, for a scenario that learns in minutes on 2 cores: frame
skip 4 (24 tics per agent step; the other published setting), learning rate 2.5e-4, target
network synced every 100 updates, learning from 500 observations on, epsilon annealed within the
first half of the budget, basic's own 300-tic timeout.
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(__file__))
from harness import report  # noqa: E402


def settings(observations: int, port: int, root: str, workers: int = 2) -> list:
    anneal_frames = observations // 2 * 6
    return ["--env.scenario", "basic", "--env.max_episode_frames", "0", "--env.frame_skip", "4",
            "--dqn.learning_starts", "500", "--dqn.lr", "2.5e-4", "--dqn.lr_final", "2.5e-5",
            "--dqn.epsilon_anneal_frames", str(anneal_frames), "--dqn.target_update_period", "100",
            "--dqn.replay_ratio", "1", "--run.total_observations", str(observations),
            "--run.run_root", root, "--service.port", str(port), "--workers", str(workers),
            "--run.progress_interval_s", "5"]


def train_and_evaluate(observations: int, port: int, episodes: int = 30, root: str | None = None) -> dict:
    from actor.evaluate import evaluate
    from common.checkpoint import load_latest
    from common.config import Config

    root = root or tempfile.mkdtemp(prefix="learn-basic-")
    t0 = time.time()
    r = subprocess.run([sys.executable, "-m", "doomfleet.cli", "train", *settings(observations, port, root)],
                       capture_output=True, text=True, timeout=3600)
    if r.returncode != 0:
        raise RuntimeError(f"training failed:\n{r.stderr[-3000:]}")
    train_s = time.time() - t0
    (run_dir,) = glob.glob(os.path.join(root, "basic__dqn__*"))
    cfg = Config.from_dict(json.load(open(os.path.join(run_dir, "config.json"))))
    state = load_latest(os.path.join(run_dir, "checkpoints"))
    learned = evaluate(cfg.env, state["net"], state["algo"]["online"], episodes, cfg.dqn.eval_epsilon)
    random_ = evaluate(cfg.env, state["net"], None, episodes, 1.0)
    last = [json.loads(line) for line in open(os.path.join(run_dir, "metrics.jsonl"))][-1]
    return {"observations": last["charts/observations"], "frames": last["charts/frames"],
            "updates": last["charts/updates"], "train_s": train_s,
            "random_score": random_["score_mean"], "learned_score": learned["score_mean"],
            "random_raw": random_["raw_score_mean"], "learned_raw": learned["raw_score_mean"],
            "learned_steps": learned["steps_mean"], "random_steps": random_["steps_mean"], "run_dir": run_dir}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--observations", type=int, default=6000)
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--port", type=int, default=47200)
    args = ap.parse_args()
    row = train_and_evaluate(args.observations, args.port, args.episodes)
    report("DQN learns basic (eval epsilon 0.05 vs random, same seeds)", [row],
           {"score gain over random": row["learned_score"] - row["random_score"]})


if __name__ == "__main__":
    main()
