"""Play episodes with frozen weights and report their scores (evaluation, thesis 5.4).

Evaluation episodes never reach a replay memory or a gradient: they run here, in a process of
their own, from a checkpoint's weights.
"""
from __future__ import annotations

import numpy as np
import torch

from actor.env import DoomEnv
from actor.policy import make_policy
from common.config import EnvConfig
from common.networks import build_network, to_arrays


def play(env: DoomEnv, policy, episodes: int) -> list:
    """Returns one dict per episode: score (normalized rewards), raw_score, steps, kills."""
    out = []
    for _ in range(episodes):
        stack = env.reset()
        policy.begin_episode()
        score, steps = 0.0, 0
        while True:
            r = env.step(policy.act(stack)[0])
            score += r.reward
            steps += 1
            if r.terminal or r.truncated:
                break
            stack = env.stack
        out.append({"score": score, "raw_score": env.episode_raw_score, "steps": steps, "kills": env.kills()})
    return out


def evaluate(env_cfg: EnvConfig, net: dict, weights: dict | None, episodes: int, epsilon: float,
             seed: int = 12345, algo: str = "dqn") -> dict:
    """Mean and spread of the score over `episodes`; weights None plays uniformly at random
    (epsilon applies to DQN; an A3C policy is sampled)."""
    torch.set_num_threads(1)
    env = DoomEnv(env_cfg, seed)
    if weights is None:
        algo = "dqn"  # epsilon-greedy without weights: uniform random actions
    policy = make_policy(algo, net, seed)
    if weights is not None:
        model = build_network(algo, net)
        model.load_state_dict(weights)
        policy.load(0, to_arrays(model))
        policy.epsilon = epsilon
    try:
        eps = play(env, policy, episodes)
    finally:
        env.close()
    scores = np.array([e["score"] for e in eps])
    raw = np.array([e["raw_score"] for e in eps])
    return {"episodes": episodes, "score_mean": float(scores.mean()), "score_std": float(scores.std()),
            "raw_score_mean": float(raw.mean()), "steps_mean": float(np.mean([e["steps"] for e in eps])),
            "kills_mean": float(np.mean([e["kills"] for e in eps]))}
