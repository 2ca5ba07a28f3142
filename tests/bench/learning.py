"""Shared by the learning benchmarks: train through the whole system with `doomfleet train`,
then evaluate the final checkpoint beside a uniformly random policy on the same seeds."""
from __future__ import annotations

import glob
import json
import os
import subprocess
import sys
import time


def train_then_evaluate(flags: list, root: str, episodes: int) -> dict:
    """`flags` must put the run under `root` (--run.run_root), where it must be the only run."""
    from actor.evaluate import evaluate
    from common.checkpoint import load_latest, network_weights
    from common.config import Config

    t0 = time.time()
    r = subprocess.run([sys.executable, "-m", "doomfleet.cli", "train", *flags],
                       capture_output=True, text=True, timeout=3600)
    if r.returncode != 0:
        raise RuntimeError(f"training failed:\n{r.stderr[-3000:]}")
    train_s = time.time() - t0
    (run_dir,) = glob.glob(os.path.join(root, "*__*__*"))
    cfg = Config.from_dict(json.load(open(os.path.join(run_dir, "config.json"))))
    _, net, weights = network_weights(load_latest(os.path.join(run_dir, "checkpoints")))
    # DQN plays epsilon-greedily with the thesis's evaluation epsilon; A3C samples its policy.
    learned = evaluate(cfg.env, net, weights, episodes, cfg.dqn.eval_epsilon)
    random_ = evaluate(cfg.env, net, None, episodes, 1.0)
    last = [json.loads(line) for line in open(os.path.join(run_dir, "metrics.jsonl"))][-1]
    return {"observations": last["run/observations"], "frames": last["run/frames"],
            "updates": last["run/updates"], "train_s": train_s,
            "random_score": random_["score_mean"], "learned_score": learned["score_mean"],
            "random_raw": random_["raw_score_mean"], "learned_raw": learned["raw_score_mean"],
            "learned_steps": learned["steps_mean"], "random_steps": random_["steps_mean"],
            "learned_kills": learned["kills_mean"], "random_kills": random_["kills_mean"],
            "lag_p90": last.get("offpolicy/lag_p90"), "run_dir": run_dir,
            "learned_episodes": [e["raw_score"] for e in learned["per_episode"]]}
