"""Play episodes with frozen weights and report their scores and behaviour (thesis 5.4, 5.5).

Evaluation never reaches a replay memory or a gradient: it runs here, in a process of its own,
from a checkpoint's weights, and talks to no learner. The learner starts one after each epoch:

    doomfleet evaluate --config RUN/config.json --checkpoint RUN/checkpoints/epoch_0001.pt \\
        --observations 10000 --out RUN/epochs/epoch_0001.eval.json

Behaviour statistics follow the thesis's discussion (5.5): how often each action is chosen, how
often the agent shoots, how long it is stuck (a movement action that leaves its position
unchanged), items and weapons picked up, kills and deaths per episode.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np
import torch
import vizdoom as vzd

from actor.env import DoomEnv
from actor.policy import Policy
from common.acting import rule_of
from common.config import EVAL_SEED, Config, ConfigError, EnvConfig, load_json
from common.files import write_json
from common.flags import add_options, read_options
from common.networks import build_network, to_arrays
from common.options import EvaluateOptions

MOVES = ("MOVE_FORWARD", "MOVE_BACKWARD", "MOVE_LEFT", "MOVE_RIGHT")
WEAPON_SLOTS = [getattr(vzd.GameVariable, f"WEAPON{i}") for i in range(10)]
STUCK_DISTANCE = 0.5  # map units: a move that shifts the player less than this is a move into a wall


class Tracker:
    """Game variables sampled around each step, turned into one episode's behaviour counts."""

    def __init__(self, env: DoomEnv):
        self.env, self.g = env, env.game
        self.moves = [n in MOVES for n in env.action_names]
        self.attacks = [n == "ATTACK" for n in env.action_names]

    def _var(self, v) -> float:
        return float(self.g.get_game_variable(v))

    def _pos(self) -> tuple:
        return self._var(vzd.GameVariable.POSITION_X), self._var(vzd.GameVariable.POSITION_Y)

    def begin(self) -> None:
        self.counts = np.zeros(len(self.moves), np.int64)
        self.stuck = self.moved = 0
        self.weapons0 = sum(self._var(w) > 0 for w in WEAPON_SLOTS)
        self.items0 = self._var(vzd.GameVariable.ITEMCOUNT)
        self.pos = self._pos()

    def step(self, action: int, terminal: bool) -> None:
        self.counts[action] += 1
        if not terminal:  # after the game's end the position means nothing (counters still hold)
            pos = self._pos()
            if self.moves[action]:
                self.moved += 1
                self.stuck += math.dist(pos, self.pos) < STUCK_DISTANCE
            self.pos = pos

    def episode(self) -> dict:
        """Counters are read once, at the end (ViZDoom keeps them readable after the game's end)."""
        steps = int(self.counts.sum())
        weapons = max(0, sum(self._var(w) > 0 for w in WEAPON_SLOTS) - self.weapons0)
        return {"kills": self._var(vzd.GameVariable.KILLCOUNT), "deaths": float(self.g.is_player_dead()),
                "items": self._var(vzd.GameVariable.ITEMCOUNT) - self.items0,
                "weapons": float(weapons), "action_counts": self.counts.tolist(),
                "attack_steps": int(self.counts[self.attacks].sum()), "move_steps": self.moved,
                "stuck_steps": self.stuck, "steps": steps}


def play(env: DoomEnv, policy, episodes: int | None = None, observations: int | None = None,
         on_step=None, on_reset=None) -> tuple[list, int]:
    """Play until `episodes` episodes or `observations` agent steps. Returns the finished
    episodes (score = sum of normalized rewards, raw_score, steps, frames, behaviour counts) and
    the observations played; an episode cut short by the observation budget is left out,
    unless no episode finished. `on_reset(env)` and `on_step(env, action, result)` see every
episode start and step (recording)."""
    out, played = [], 0
    tracker = Tracker(env)
    while (episodes is None or len(out) < episodes) and (observations is None or played < observations):
        stack = env.reset()
        if on_reset is not None:
            on_reset(env)
        policy.begin_episode()
        tracker.begin()
        score, cut = 0.0, False
        while True:
            action = policy.act(stack)[0]
            r = env.step(action)
            tracker.step(action, r.terminal)
            if on_step is not None:
                on_step(env, action, r)
            score += r.reward
            played += 1
            if r.terminal or r.truncated:
                break
            if observations is not None and played >= observations:
                cut = True
                break
            stack = env.stack
        if cut and out:
            break
        out.append({"score": score, "raw_score": env.episode_raw_score, "frames": env.frames_played,
                    "truncated": bool(r.truncated), "cut": cut, **tracker.episode()})
    return out, played


def summarize(episodes: list, action_names: list, observations: int) -> dict:
    """The `eval/...` figures of an evaluation: means over its episodes."""
    def mean(key):
        return float(np.mean([e[key] for e in episodes]))

    steps = sum(e["steps"] for e in episodes)
    counts = np.sum([e["action_counts"] for e in episodes], axis=0)
    moves = sum(e["move_steps"] for e in episodes)
    out = {"eval/observations": observations, "eval/episodes": len(episodes),
           "eval/frames": int(sum(e["frames"] for e in episodes)),
           "eval/score_mean": mean("score"), "eval/score_std": float(np.std([e["score"] for e in episodes])),
           "eval/raw_score_mean": mean("raw_score"), "eval/kills_mean": mean("kills"),
           "eval/deaths_mean": mean("deaths"), "eval/length_mean": mean("steps"),
           "eval/items_mean": mean("items"), "eval/weapons_mean": mean("weapons"),
           "eval/attack_fraction": sum(e["attack_steps"] for e in episodes) / max(steps, 1),
           "eval/stuck_fraction": sum(e["stuck_steps"] for e in episodes) / max(moves, 1)}
    out.update({f"eval/action_{n}": float(c) / max(steps, 1) for n, c in zip(action_names, counts)})
    return out


def make_eval_policy(net: dict, weights: dict | None, epsilon: float, seed: int) -> Policy:
    """The network's own acting rule (its head's: common/acting.py) with frozen weights; no
    weights: the `uniform` rule, every action equally likely."""
    if weights is None:
        return Policy({**net, "head": "uniform"}, seed)
    policy = Policy(net, seed)
    model = build_network(net)
    model.load_state_dict(weights)
    policy.load(0, to_arrays(model))
    policy.epsilon = epsilon
    return policy


def evaluate(env_cfg: EnvConfig, net: dict, weights: dict | None, episodes: int | None, epsilon: float,
             seed: int = EVAL_SEED, observations: int | None = None) -> dict:
    """Mean and spread of the score over `episodes` (or over `observations` agent steps), with
    the behaviour statistics; weights None plays uniformly at random."""
    torch.set_num_threads(1)
    env = DoomEnv(env_cfg, seed, evaluation=True)
    policy = make_eval_policy(net, weights, epsilon, seed)
    try:
        eps, played = play(env, policy, episodes, observations)
        names = env.action_names
    finally:
        env.close()
    s = summarize(eps, names, played)
    return {"episodes": len(eps), "score_mean": s["eval/score_mean"], "score_std": s["eval/score_std"],
            "raw_score_mean": s["eval/raw_score_mean"], "steps_mean": s["eval/length_mean"],
            "kills_mean": s["eval/kills_mean"], "summary": s, "per_episode": eps, "action_names": names}


class ExportedPolicy:
    """play()'s policy over an exported agent (doomfleet_client.LocalPolicy): a session per
    episode, so a recurrent state begins each episode fresh, as on an actor."""

    def __init__(self, local, epsilon: float):
        self.local, self.epsilon, self.session = local, epsilon, None

    def begin_episode(self) -> None:
        self.session = self.local.session()

    def act(self, stack: np.ndarray) -> tuple:
        return self.session.act(stack, epsilon=self.epsilon)["action"], None


def evaluate_model(folder: str, episodes: int | None, epsilon: float | None, seed: int = EVAL_SEED,
                   observations: int | None = None) -> dict:
    """evaluate()'s figures for an exported agent's folder (`doomfleet export`), played by
    LocalPolicy with onnxruntime; epsilon None: the export's evaluation epsilon."""
    from doomfleet_client.local import LocalPolicy

    local = LocalPolicy(folder, seed=seed)
    eps = local.config["eval_epsilon"] if epsilon is None else epsilon
    env = DoomEnv(local.env, seed, evaluation=True)
    try:
        played, steps = play(env, ExportedPolicy(local, eps), episodes, observations)
        names = env.action_names
    finally:
        env.close()
    s = summarize(played, names, steps)
    return {"algo": local.config.get("algo"), "epsilon": eps, "episodes": len(played), "summary": s,
            "per_episode": played, "action_names": names}


def add_args(p: argparse.ArgumentParser) -> None:
    add_options(p, EvaluateOptions)
    p.add_argument("--log-level", default="warning", help=argparse.SUPPRESS)


def run(args) -> int:
    from common.checkpoint import CheckpointError, load_file, network_weights
    from common.scenario import obs_spec

    try:
        o = read_options(args, EvaluateOptions)
        if not o.observations and not o.episodes:
            raise ConfigError("give --observations or --episodes")
    except ConfigError as e:
        print(f"evaluation failed: {e}", file=sys.stderr)
        return 2
    try:
        os.nice(5)  # training comes first on a shared machine
    except OSError:
        pass
    t0 = time.time()
    if o.model:
        from doomfleet_client.local import ModelFolderError

        try:
            r = evaluate_model(o.model, o.episodes or None, None if o.epsilon < 0 else o.epsilon, o.seed,
                               o.observations or None)
        except (ModelFolderError, ConfigError, OSError, ValueError) as e:
            print(f"evaluation failed: {e}", file=sys.stderr)
            return 2
        return _written(o, r["algo"], o.model, r["epsilon"], r, t0)
    if not o.config:
        print("evaluation failed: give --config (the run's config.json), or --model (an exported agent)", file=sys.stderr)
        return 2
    try:
        cfg = Config.from_dict(load_json(o.config), only_known=True)
        algo, weights, net = "random", None, None
        if o.checkpoint and not o.random:
            algo, net, weights = network_weights(load_file(o.checkpoint))
        if net is None:
            spec = obs_spec(cfg.env)
            net = {"arch": cfg.net.arch, "head": "uniform", "history": spec.history, "height": spec.height,
                   "width": spec.width, "n_actions": spec.n_actions}
        eps = rule_of(net).eval_epsilon(cfg) if o.epsilon < 0 else o.epsilon  # the run's, as its head reads it
        r = evaluate(cfg.env, net, weights, o.episodes or None, eps, o.seed, o.observations or None)
    except (ConfigError, CheckpointError, OSError, ValueError) as e:
        print(f"evaluation failed: {e}", file=sys.stderr)
        return 2
    return _written(o, algo, o.checkpoint or None, eps, r, t0)


def _written(o, algo: str, source, eps: float, r: dict, t0: float) -> int:
    """Write an evaluation's JSON (--out) and print its line."""
    write_json(o.out, {"algo": algo, ("model" if o.model else "checkpoint"): source, "seed": o.seed, "epsilon": eps,
                       "seconds": time.time() - t0, "action_names": r["action_names"],
                       "summary": r["summary"], "episodes": r["per_episode"]})
    s = r["summary"]
    print(f"{s['eval/episodes']} episodes, {s['eval/observations']} observations: score "
          f"{s['eval/score_mean']:.2f} ± {s['eval/score_std']:.2f}, kills {s['eval/kills_mean']:.2f}", flush=True)
    return 0


def main(argv=None) -> int:
    from common.logs import setup_logging

    ap = argparse.ArgumentParser(prog="doomfleet evaluate", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    add_args(ap)
    args = ap.parse_args(argv)
    setup_logging(args.log_level)
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
