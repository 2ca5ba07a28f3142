"""`doomfleet play --server tcp://HOST:PORT`: a ViZDoom game on this machine, driven through
the policy client. Each step's raw screens go to the server, which preprocesses and stacks
them per session as an actor would and answers with the action."""
from __future__ import annotations

import sys

from doomfleet_client import PolicyClient, PolicyServerError


def play(server: str, episodes: int, seed: int = 7, epsilon: float | None = None, timeout_s: float = 5.0,
         keys: str | None = None) -> list:
    from actor.env import DoomEnv
    from common.config import Config

    client = PolicyClient(server, timeout_s=timeout_s, keys=keys)
    try:
        info = client.info()
        env_cfg = Config.from_dict({"env": info["env"]}).env  # the server's preprocessing, checked
        eps = (0.05 if info["algo"] == "dqn" else 0.0) if epsilon is None else epsilon
        env = DoomEnv(env_cfg, seed)
        env.keep_screens = True
        out = []
        try:
            for _ in range(episodes):
                env.reset()
                session = client.session()
                screens, score, steps, versions = env.screens, 0.0, 0, set()
                while True:
                    r = session.act(screens, epsilon=eps)
                    versions.add(r["version"])
                    step = env.step(r["action"])
                    score += step.reward
                    steps += 1
                    if step.terminal or step.truncated:
                        break
                    screens = env.screens
                client.reset(session)
                out.append({"score": score, "raw_score": env.episode_raw_score, "steps": steps,
                            "kills": env.kills(), "versions": sorted(versions)})
        finally:
            env.close()
        return out
    finally:
        client.close()


def run(args) -> int:
    try:
        eps = play(args.server, args.episodes, args.seed, args.epsilon, args.timeout_s, args.keys)
    except PolicyServerError as e:
        print(f"cannot play: {e}", file=sys.stderr)
        return 2
    for i, e in enumerate(eps, 1):
        print(f"episode {i}: score {e['score']:g} (raw {e['raw_score']:g}), {e['steps']} steps, kills {e['kills']:g}, "
              f"weights v{e['versions'][0]}" + (f"..v{e['versions'][-1]}" if len(e["versions"]) > 1 else ""))
    scores = [e["score"] for e in eps]
    print(f"mean score {sum(scores) / len(scores):.2f} over {len(eps)} episodes")
    return 0
