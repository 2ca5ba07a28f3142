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
import os
import sys
import tempfile

sys.path.insert(0, os.path.dirname(__file__))
from harness import report  # noqa: E402
from learning import train_then_evaluate  # noqa: E402


def settings(observations: int, port: int, root: str, workers: int = 2, replay_ratio: float = 1.0,
             batch_size: int = 64) -> list:
    anneal_frames = observations // 2 * 6
    return ["--env.scenario", "basic", "--env.max_episode_frames", "0", "--env.frame_skip", "4",
            "--dqn.learning_starts", "500", "--dqn.lr", "2.5e-4", "--dqn.lr_final", "2.5e-5",
            "--dqn.epsilon_anneal_frames", str(anneal_frames), "--dqn.target_update_period", "100",
            "--dqn.replay_ratio", str(replay_ratio), "--dqn.batch_size", str(batch_size), "--run.total_observations", str(observations),
            "--run.run_root", root, "--service.port", str(port), "--workers", str(workers),
            "--run.progress_interval_s", "5"]


def train_and_evaluate(observations: int, port: int, episodes: int = 30, root: str | None = None,
                       replay_ratio: float = 1.0, workers: int = 2, batch_size: int = 64) -> dict:
    root = root or tempfile.mkdtemp(prefix="learn-basic-")
    return train_then_evaluate(settings(observations, port, root, workers, replay_ratio, batch_size), root, episodes)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--observations", type=int, default=6000)
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--port", type=int, default=47200)
    ap.add_argument("--replay-ratio", type=float, default=1.0, help="updates per observation (default 1, the thesis)")
    ap.add_argument("--workers", type=int, default=2, help="actor processes (default 2)")
    ap.add_argument("--batch-size", type=int, default=64, help="transitions per update (default 64, the thesis)")
    args = ap.parse_args()
    row = train_and_evaluate(args.observations, args.port, args.episodes, replay_ratio=args.replay_ratio,
                             workers=args.workers, batch_size=args.batch_size)
    report("DQN learns basic (eval epsilon 0.05 vs random, same seeds)", [row],
           {"score gain over random": row["learned_score"] - row["random_score"]})


if __name__ == "__main__":
    main()
