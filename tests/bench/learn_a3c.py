"""LSTM-A3C on ViZDoom's `defend_the_center` through the whole system (learner and actor
processes over loopback sockets), then the final checkpoint evaluated (sampling its policy)
beside a uniformly random policy on the same seeds.

    python tests/bench/learn_a3c.py --observations 40000 --workers 4

defend_the_center: monsters close in from all sides; +1 per kill, -1 at death, 26 bullets.
Random play kills about one monster before it dies. Settings that differ from the thesis, for
a scenario that learns in minutes on 2 cores: frame skip 4, action repeat 1 and history 4 (the
agent turns 4 tics per step; 24 tics, the thesis's 6 frames of skip 4, overshoots monsters),
learning rate 3e-4 decayed to 3e-5, LSTM of 128, 4 actors instead of the thesis's 16.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile

sys.path.insert(0, os.path.dirname(__file__))
from harness import report  # noqa: E402
from learning import train_then_evaluate  # noqa: E402


def settings(observations: int, port: int, root: str, workers: int, lr: float, extra=()) -> list:
    return [*extra, "--run.algo", "a3c", "--env.scenario", "defend_the_center", "--env.max_episode_frames", "0",
            "--env.frame_skip", "4", "--env.action_repeat", "1", "--env.history", "4",
            "--a3c.lr", str(lr), "--a3c.lr_final", str(lr / 10), "--a3c.lstm_size", "128",
            "--run.total_observations", str(observations), "--run.run_root", root, "--service.port", str(port),
            "--workers", str(workers), "--run.progress_interval_s", "5", "--run.publish_interval_s", "0.1"]


def train_and_evaluate(observations: int, port: int, workers: int = 4, episodes: int = 30,
                       root: str | None = None, lr: float = 3e-4, extra=()) -> dict:
    root = root or tempfile.mkdtemp(prefix="learn-a3c-")
    return train_then_evaluate(settings(observations, port, root, workers, lr, extra), root, episodes)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--observations", type=int, default=40000)
    ap.add_argument("--workers", type=int, default=4)
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--batch-rollouts", type=int, default=1, help="--a3c.batch_rollouts")
    ap.add_argument("--port", type=int, default=47300)
    ap.add_argument("--vtrace", action="store_true", help="--a3c.correction vtrace")
    args = ap.parse_args()
    extra = ["--a3c.batch_rollouts", str(args.batch_rollouts)]
    if args.vtrace:
        extra += ["--a3c.correction", "vtrace"]
    row = train_and_evaluate(args.observations, args.port, args.workers, args.episodes, lr=args.lr, extra=extra)
    report("LSTM-A3C learns defend_the_center (sampling its policy vs random, same seeds)", [row],
           {"score gain over random": row["learned_score"] - row["random_score"],
            "learned/random kills": row["learned_kills"] / max(row["random_kills"], 1e-9)})


if __name__ == "__main__":
    main()
