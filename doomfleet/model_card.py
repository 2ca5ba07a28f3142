"""The model card of an exported agent (README.md), in the Hugging Face Hub's format: YAML
metadata whose `model-index` names the task, the dataset (the scenario) and the metrics with
their mean ± standard deviation over the evaluation's episodes (as Sample Factory's and SB3's
cards do), then what the agent is, how to run it, how it was trained and how to reproduce the
evaluation."""
from __future__ import annotations

import numpy as np

ALGOS = {"dqn": "DQN", "a3c": "LSTM-A3C"}


def spread(values: list) -> tuple[float, float]:
    return float(np.mean(values)), float(np.std(values))


def _metric(kind: str, name: str, values: list) -> list:
    mean, std = spread(values)
    return [f"    - type: {kind}", f"      value: {mean:.2f} +/- {std:.2f}", f"      name: {name}",
            "      verified: false"]


def card(exported: dict, results: dict, options) -> str:
    """README.md for an export: exported is its config.json, results its results.json."""
    env, episodes = exported["env"], results["episodes"]
    scenario, algo = env["scenario"], exported["algo"]
    name = f"{ALGOS.get(algo, algo)} on ViZDoom {scenario}"
    raw = [e["raw_score"] for e in episodes]
    kills = [e["kills"] for e in episodes]
    meta = ["---", "library_name: doomfleet", "tags:", "- deep-reinforcement-learning", "- reinforcement-learning",
            "- vizdoom", "- doomfleet", "model-index:", f"- name: {name}", "  results:", "  - task:",
            "      type: reinforcement-learning", "      name: reinforcement-learning", "    dataset:",
            f"      name: {scenario}", f"      type: {scenario}", "    metrics:",
            *_metric("mean_reward", "mean_reward", raw), *_metric("kills", "kills_per_episode", kills), "---"]
    m_raw, s_raw = spread(raw)
    m_k, s_k = spread(kills)
    s = results["summary"]
    eps = results["epsilon"]
    rows = [f"| {k} | {v} |" for k, v in (
        ("scenario", scenario), ("screen, downsample, gray", f"{env['screen']}, {env['downsample']}, {env['grayscale']}"),
        ("history, frame skip, action repeat", f"{env['history']}, {env['frame_skip']}, {env['action_repeat']}"),
        ("actions", ", ".join(exported["action_names"])), ("head, acting", f"{exported['head']}, {exported['acting']}"),
        ("trained", f"{exported['observations']:,} observations, {exported['updates']:,} updates (weights "
                    f"v{exported['weights_version']}, run {exported['run_id']})"))]
    body = f"""
# {name}

A doomfleet agent that plays ViZDoom's `{scenario}` from raw pixels: {ALGOS.get(algo, algo)} over the thesis's
convolutional network ("Deep Reinforcement Learning From Raw Pixels in Doom"), trained by doomfleet's
distributed actors and learner.

**Evaluation** ({len(episodes)} episodes, evaluation seeds from {results['seed']}, epsilon {eps:g}): the game's
reward **{m_raw:.2f} ± {s_raw:.2f}**, kills **{m_k:.2f} ± {s_k:.2f}** per episode (mean ± standard deviation over
episodes); episodes last {s['eval/length_mean']:.0f} decisions on average. `results.json` holds every episode.

| | |
|---|---|
{chr(10).join(rows)}

## Files

- `model.onnx`: the acting network. Input `obs`: uint8 stacks (batch, {exported['obs']['history']}, \
{exported['obs']['height']}, {exported['obs']['width']}) of preprocessed frames (the model scales them);
  outputs {', '.join(f'`{o}`' for o in exported['outputs'])}{_state_line(exported)}.
- `model.safetensors`: the same weights for doomfleet's torch network; `config.json`: what a player needs
  to feed the model; `run_config.json`: the run's whole config; `replay.mp4`: one episode, when recorded.

## Use it

```python
from doomfleet_client import LocalPolicy    # numpy and onnxruntime: no torch

policy = LocalPolicy("THIS_FOLDER")
with policy.session() as s:                 # one episode: raw ViZDoom screens in, actions out
    action = s.act(game.get_state().screen_buffer)["action"]
```

```bash
doomfleet play --model THIS_FOLDER --episodes 3
```

## Reproduce

```bash
doomfleet train --config THIS_FOLDER/run_config.json                  # the training run's settings
doomfleet evaluate --model THIS_FOLDER --episodes {len(episodes)} --seed {results['seed']} \\
    --epsilon {eps:g} --out results.json                              # this evaluation
```
"""
    return "\n".join(meta) + "\n" + body


def _state_line(exported: dict) -> str:
    if not exported["state"]:
        return ""
    parts = ", ".join(f"`{s['name']}` ({s['size']})" for s in exported["state"])
    return f"; the recurrent state {parts} goes in, and comes out as `NAME_next`, at each step (zeros to begin an episode)"
