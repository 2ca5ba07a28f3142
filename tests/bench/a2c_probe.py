"""A3C's learning rule alone: synchronous, on-policy A2C in one process, with doomfleet's own
game wrapper, network, acting step and A3C update, and no sockets, actors or policy lag.

    python tests/bench/a2c_probe.py --config configs/basic.toml --seconds 150 \\
        --set a3c.normalize_advantages=false

If the learner service's A3C fails on a scenario and this fails the same way, the defect is in
the learning rule or the network, not in the distributed system. Every `--every` updates it
prints the mean raw score of the last 100 episodes, the policy's entropy, the mean action
probabilities, how much they vary across the batch's states (`p_std`: near 0 is a policy that
ignores its input), the mean value, and the share of the trunk's output units that are zero
for every state of the batch (`dead`).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
import tomllib

import numpy as np
import torch

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))
from actor.env import DoomEnv  # noqa: E402
from common.acting import acting_for  # noqa: E402
from common.config import Config, ConfigError, load_toml, merge  # noqa: E402
from learner.algos.a3c.trainer import A3C, describe  # noqa: E402
from learner.algos.a3c.rollouts import Rollout  # noqa: E402


def settings(path: str, overrides: list) -> Config:
    cfg = Config()
    if path:
        merge(cfg, load_toml(path), path)
    for item in overrides:
        key, _, value = item.partition("=")
        section, _, name = key.partition(".")
        try:  # a TOML value (true, 1e-4, "adam"), or else the text itself
            value = tomllib.loads(f"v = {value}")["v"]
        except tomllib.TOMLDecodeError:
            pass
        merge(cfg, {section: {name: value}}, "--set: ")
    return cfg


def rollout(env: DoomEnv, acting, stack, state, steps: int, scores: list):
    """Up to `steps` agent steps of one game; returns the rollout, the next stack and state."""
    h0 = tuple(np.array(s.numpy(), np.float32) for s in state)
    states, actions, rewards, logps = [stack], [], [], []
    terminal = truncated = False
    for _ in range(steps):
        step = acting.step(stack[None], state, outputs=False)
        state = step.state
        result = env.step(int(step.actions[0]))
        actions.append(int(step.actions[0]))
        rewards.append(result.reward)
        logps.append(float(step.logp[0]))
        terminal, truncated = result.terminal, result.truncated
        if not terminal:
            states.append(env.stack)
        if terminal or truncated:
            scores.append(env.episode_raw_score)
            stack, state = env.reset(), acting.initial_state(1)
            break
        stack = env.stack
    r = Rollout("probe", np.stack(states), np.array(actions, np.int64), np.array(rewards, np.float32),
                np.array(logps, np.float32), h0[0], h0[1], terminal, truncated, 0)
    return r, stack, state


def probe(algo: A3C, rollouts: list) -> dict:
    with torch.no_grad():
        logits, values = algo._forward(rollouts)
        probs = torch.softmax(logits[:-1], -1).reshape(-1, logits.shape[-1])
        feats = algo.model.trunk(torch.from_numpy(np.concatenate([r.states for r in rollouts])))
    return {"probs": " ".join(f"{x:.2f}" for x in probs.mean(0).tolist()), "p_std": float(probs.std(0).mean()),
            "value": float(values.mean()), "dead": float((feats.max(0).values <= 0).float().mean())}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default="configs/basic.toml", help="a preset (default configs/basic.toml)")
    ap.add_argument("--set", nargs="*", default=[], metavar="SECTION.FIELD=VALUE", help="overrides, e.g. a3c.lr=1e-4")
    ap.add_argument("--seconds", type=float, default=150.0)
    ap.add_argument("--every", type=int, default=50, help="updates between lines (default 50)")
    args = ap.parse_args()
    try:
        cfg = settings(args.config, args.set)
    except ConfigError as e:
        sys.exit(f"a2c_probe: {e}")
    torch.set_num_threads(1)
    n, steps = cfg.a3c.batch_rollouts, cfg.a3c.rollout_steps
    envs = [DoomEnv(cfg.env, seed=cfg.run.seed + 1000 * (i + 1)) for i in range(n)]
    spec = envs[0].spec
    net = {"arch": cfg.net.arch, "history": spec.history, "height": spec.height, "width": spec.width,
           "n_actions": spec.n_actions}
    algo = A3C(cfg.a3c, net, 10**9, cfg.run.seed)
    acting = acting_for(describe(net, cfg.a3c), cfg.run.seed, model=algo.model)
    stacks = [env.reset() for env in envs]
    states = [acting.initial_state(1) for _ in envs]
    scores: list = []
    start, observations = time.monotonic(), 0
    print(f"{n} games x {steps} steps per update, {spec}")
    while time.monotonic() - start < args.seconds:
        batch = []
        for i, env in enumerate(envs):
            r, stacks[i], states[i] = rollout(env, acting, stacks[i], states[i], steps, scores)
            batch.append(r)
            observations += len(r.actions)
        losses = algo.update(batch, observations)
        if algo.updates % args.every == 0:
            p = probe(algo, batch)
            score = np.mean(scores[-100:]) if scores else float("nan")
            print(f"{time.monotonic() - start:6.0f}s obs {observations:7d} updates {algo.updates:5d} "
                  f"episodes {len(scores):5d} score {score:7.1f} entropy {losses['losses/entropy']:.3f} "
                  f"probs [{p['probs']}] p_std {p['p_std']:.3f} value {p['value']:.2f} dead {p['dead']:.2f}", flush=True)
    for env in envs:
        env.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
