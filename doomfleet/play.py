"""`doomfleet play --server tcp://HOST:PORT`: a ViZDoom game on this machine, driven through
the policy client. Each step's raw screens go to the server, which preprocesses and stacks
them per session as an actor would and answers with the action. `--model FOLDER` plays an
exported agent (`doomfleet export`) here instead, with LocalPolicy: the same calls, no server."""
from __future__ import annotations

import sys

from common.config import EVAL_EPSILON, ConfigError
from common.flags import add_options, read_options
from common.options import PlayOptions
from doomfleet_client import PolicyClient, PolicyServerError


def add_args(p) -> None:
    add_options(p, PlayOptions)


def play(server: str, episodes: int, seed: int = 7, epsilon: float = EVAL_EPSILON, timeout_s: float = 5.0,
         keys: str | None = None, server_key: str = "learner.key", model: str = "") -> list:
    """Play `episodes` here through the policy service, or with the exported agent in `model`
    (doomfleet_client.LocalPolicy: the same calls, no server); `epsilon` is an epsilon-greedy
    policy's exploration (a sampling policy ignores it)."""
    from actor.env import DoomEnv
    from common.config import EnvConfig, from_known_fields

    if model:
        from doomfleet_client import LocalPolicy

        client = LocalPolicy(model, seed=seed)
    else:
        client = PolicyClient(server, timeout_s=timeout_s, keys=keys, server_key=server_key)
    try:
        info = client.info()
        where = f"{model}/config.json" if model else "the server's"
        env_cfg, _ = from_known_fields(EnvConfig, info["env"], f"{where} env.")  # its preprocessing, checked
        env = DoomEnv(env_cfg, seed, evaluation=True)
        env.keep_screens = True
        out = []
        try:
            for _ in range(episodes):
                env.reset()
                session = client.session()
                screens, score, steps, versions = env.screens, 0.0, 0, set()
                while True:
                    r = session.act(screens, epsilon=epsilon)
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
        o = read_options(args, PlayOptions)
        if bool(o.server) == bool(o.model):
            raise ConfigError("give --server tcp://HOST:PORT (a policy service) or --model FOLDER (an export), one of them")
        eps = play(o.server, o.episodes, o.seed, o.epsilon, o.timeout_s, o.keys or None, o.server_key, o.model)
    except (PolicyServerError, ConfigError, ValueError) as e:
        print(f"cannot play: {e}", file=sys.stderr)
        return 2
    for i, e in enumerate(eps, 1):
        print(f"episode {i}: score {e['score']:g} (raw {e['raw_score']:g}), {e['steps']} steps, kills {e['kills']:g}, "
              f"weights v{e['versions'][0]}" + (f"..v{e['versions'][-1]}" if len(e["versions"]) > 1 else ""))
    scores = [e["score"] for e in eps]
    print(f"mean score {sum(scores) / len(scores):.2f} over {len(eps)} episodes")
    return 0
