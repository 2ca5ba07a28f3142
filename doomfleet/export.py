"""`doomfleet export CHECKPOINT OUT/`: a trained agent as one folder that runs anywhere.

    doomfleet export runs/deathmatch__a3c__1__.../ agents/deathmatch_a3c --episodes 20
    python -c "from doomfleet_client import LocalPolicy; print(LocalPolicy('agents/deathmatch_a3c').info())"
    doomfleet evaluate --model agents/deathmatch_a3c --episodes 20 --out results.json
    doomfleet play --model agents/deathmatch_a3c

OUT/ holds:
  model.onnx         the acting network (a uint8 stack in, scaled inside; Q-values, or logits and
                     a value and, for LSTM-A3C, the LSTM state in and out; a dynamic batch);
                     checked with onnx's checker and against torch's outputs on the game's stacks
  model.safetensors  the weights (no pickle), loadable back into doomfleet's network
  config.json        what a player needs to feed it: the preprocessing, history, frame skip,
                     action repeat, action names, the acting rule, the versions
  run_config.json    the run's whole config (`doomfleet train --config OUT/run_config.json`)
  results.json       an evaluation of the exported model itself (--episodes, on evaluation seeds)
  replay.mp4         one episode of it (--video false: none)
  README.md          a model card in the Hugging Face Hub's format (its model-index: the task,
                     mean_reward ± std over the evaluation's episodes)

`doomfleet_client.LocalPolicy("OUT/")` runs it with onnxruntime and no torch. `--push REPO_ID`
uploads the folder to the Hugging Face Hub once a token is configured (HF_TOKEN, or `hf auth
login`). The folder is written beside OUT and moved into place whole: an interrupted export
leaves no half folder, and an earlier export at OUT is replaced.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import sys
import tempfile
import time

import numpy as np

from common.config import EVAL_SEED, Config, ConfigError, load_json
from common.flags import add_options, read_options
from common.options import ExportOptions

FILES = ("model.onnx", "model.safetensors", "config.json", "run_config.json", "results.json", "README.md")
CHECK_STACKS = 32  # game stacks the ONNX outputs are checked on against torch's


def add_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("checkpoint", help="a checkpoint file (RUN/checkpoints/*.pt), or a run directory: its latest")
    p.add_argument("out", help="the folder to write (replaced if it holds an earlier export)")
    add_options(p, ExportOptions)
    p.add_argument("--log-level", default="warning", help=argparse.SUPPRESS)


def game_stacks(env_cfg, n: int, seed: int) -> np.ndarray:
    """n preprocessed stacks of the game, as an actor sees them, played with random actions."""
    from actor.env import DoomEnv

    env = DoomEnv(env_cfg, seed, evaluation=True)
    rng = np.random.default_rng(seed)
    try:
        stacks, stack = [], env.reset()
        while len(stacks) < n:
            stacks.append(stack.copy())
            r = env.step(int(rng.integers(env.obs_spec().n_actions)))
            stack = env.reset() if r.terminal or r.truncated else env.stack
        return np.stack(stacks)
    finally:
        env.close()


def check_export(model, spec: dict, local, stacks: np.ndarray) -> float:
    """The largest difference between onnxruntime's outputs and torch's on `stacks`, with a
    fresh state and with a random one (a recurrent head); ExportError above the tolerance."""
    from doomfleet.onnx_model import TOLERANCE, ExportError, largest_difference, torch_outputs

    states = [None]
    if local.state_sizes:
        rng = np.random.default_rng(0)
        states.append([rng.standard_normal((len(stacks), k)).astype(np.float32) for k in local.state_sizes])
    worst = 0.0
    for state in states:
        worst = max(worst, largest_difference(torch_outputs(model, spec, stacks, state), local.outputs(stacks, state)))
    if worst > TOLERANCE:
        raise ExportError(f"the ONNX model's outputs differ from torch's by {worst:.3g} (more than {TOLERANCE:g})")
    return worst


def evaluate_folder(folder: str, episodes: int, seed: int = EVAL_SEED, epsilon: float | None = None,
                    video: str | None = None) -> dict:
    """An evaluation of an exported agent by LocalPolicy (results.json); with `video`, one more
    episode recorded there."""
    from actor.evaluate import evaluate_model
    from doomfleet_client.local import LocalPolicy

    r = evaluate_model(folder, episodes, epsilon, seed)
    if video:
        record(LocalPolicy(folder, seed=seed), r["epsilon"], video, seed + episodes)
    return {"epsilon": r["epsilon"], "seed": seed, "action_names": r["action_names"], "summary": r["summary"],
            "episodes": r["per_episode"]}


def record(local, epsilon: float, path: str, seed: int) -> None:
    from actor.env import DoomEnv
    from actor.evaluate import ExportedPolicy, play
    from actor.watch import Recorder, VideoSink

    sink = VideoSink(path, 35.0 / local.env.frame_skip)  # Doom's 35 tics a second
    env = DoomEnv(local.env, seed, evaluation=True)
    env.keep_screens = True
    try:
        rec = Recorder(env.action_names, sink)
        play(env, ExportedPolicy(local, epsilon), episodes=1, on_step=rec.on_step, on_reset=rec.on_reset)
    finally:
        env.close()
        sink.close()


def export(checkpoint: str, out: str, o: ExportOptions) -> dict:
    """Write the folder (see the module's docstring); returns its config.json's content."""
    import onnx

    from actor.watch import run_config_of
    from common.acting import rule_of
    from common.checkpoint import latest_file, load_file, network_weights
    from common.files import write_json
    from common.networks import build_network
    from common.scenario import button_names
    from doomfleet import __version__
    from doomfleet.model_card import card
    from doomfleet.onnx_model import OPSET, export_spec, names, save_safetensors, state_sizes, to_onnx
    from doomfleet_client.local import FORMAT, FORMAT_VERSION, LocalPolicy
    from protos import PROTOCOL_VERSION

    path = latest_file(checkpoint)
    state = load_file(path)
    algo, net, weights = network_weights(state)
    run_config = o.config or run_config_of(path)
    cfg = Config.from_dict(load_json(run_config), only_known=True)
    spec = export_spec(net)
    model = build_network(net)
    model.load_state_dict(weights)
    model.eval()
    out = os.path.abspath(out)
    if os.path.isdir(out) and os.listdir(out) and not _is_export(out):
        raise ConfigError(f"{out} holds files that are not an export: give a new or empty folder")
    parent = os.path.dirname(out)
    os.makedirs(parent, exist_ok=True)
    work = tempfile.mkdtemp(prefix=f".{os.path.basename(out)}.", dir=parent)
    try:
        graph = to_onnx(model, net, spec)
        with open(os.path.join(work, "model.onnx"), "wb") as fh:
            fh.write(graph)
        onnx.checker.check_model(os.path.join(work, "model.onnx"))
        counters = state.get("counters") or {}
        inputs, outputs = names(spec)
        sizes = state_sizes(model, spec["state"]) if spec["state"] else []
        exported = {
            "format": FORMAT, "format_version": FORMAT_VERSION, "doomfleet_version": __version__,
            "protocol_version": PROTOCOL_VERSION, "algo": algo, "head": net["head"], "net": net,
            "acting": spec["acting"], "eval_epsilon": float(rule_of(net).eval_epsilon(cfg)),
            "obs": {"history": net["history"], "height": net["height"], "width": net["width"], "dtype": "uint8",
                    "layout": "(batch, history, height, width), pixel values 0-255: the model scales them"},
            "inputs": inputs, "outputs": outputs[:len(spec["outputs"])],
            "state": [{"name": n, "size": k} for n, k in sizes],
            "n_actions": net["n_actions"], "action_names": button_names(cfg.env),
            "env": dataclasses.asdict(cfg.env),
            "weights_version": int(counters.get("version", 0)), "observations": int(counters.get("observations", 0)),
            "updates": int(counters.get("updates", 0)), "run_id": state.get("run_id"),
            "checkpoint": os.path.basename(path), "exported_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "onnx": {"opset": OPSET, "file": "model.onnx"}}
        write_json(os.path.join(work, "config.json"), exported)
        shutil.copyfile(run_config, os.path.join(work, "run_config.json"))
        save_safetensors(model, os.path.join(work, "model.safetensors"),
                         {"format": "pt", "net": json.dumps(net), "algo": algo})
        local = LocalPolicy(work)
        worst = check_export(model, spec, local, game_stacks(cfg.env, CHECK_STACKS, o.seed))
        exported["onnx"]["largest_difference_from_torch"] = worst
        write_json(os.path.join(work, "config.json"), exported)
        results = evaluate_folder(work, o.episodes, o.seed, None if o.epsilon < 0 else o.epsilon,
                                  os.path.join(work, "replay.mp4") if o.video else None)
        write_json(os.path.join(work, "results.json"), results)
        with open(os.path.join(work, "README.md"), "w") as fh:
            fh.write(card(exported, results, o))
        os.chmod(work, 0o755)
        _put_in_place(work, out)
    except BaseException:
        shutil.rmtree(work, ignore_errors=True)
        raise
    return exported


def _is_export(folder: str) -> bool:
    try:
        with open(os.path.join(folder, "config.json")) as fh:
            return json.load(fh).get("format") == "doomfleet-export"
    except (OSError, ValueError, AttributeError):
        return False


def _put_in_place(work: str, out: str) -> None:
    """The finished folder at `out`, replacing an earlier export there (moved aside first, so
    `out` is never half written)."""
    old = None
    if os.path.exists(out):
        old = out + f".old-{os.getpid()}"
        os.rename(out, old)
    os.rename(work, out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def push(folder: str, repo_id: str) -> str:
    """Upload the folder to the Hugging Face Hub; the repository's URL. ConfigError when
    huggingface_hub is missing or no token is configured."""
    try:
        from huggingface_hub import HfApi, get_token
    except ImportError:
        raise ConfigError("--push needs huggingface_hub: pip install huggingface_hub") from None
    if not get_token():
        raise ConfigError("no Hugging Face token is configured (set HF_TOKEN, or run `hf auth login`); the folder "
                          f"is written at {folder}: push it with `hf upload {repo_id} {folder}`")
    api = HfApi()
    try:
        api.create_repo(repo_id, exist_ok=True)
        api.upload_folder(folder_path=folder, repo_id=repo_id, commit_message="doomfleet export")
    except Exception as e:  # the Hub's and the network's errors alike: the folder stays written
        raise ConfigError(f"the upload to {repo_id} failed ({type(e).__name__}: {str(e)[:300]}); the folder is "
                          f"written at {folder}") from None
    return f"https://huggingface.co/{repo_id}"


def run(args) -> int:
    from common.checkpoint import CheckpointError
    from doomfleet.onnx_model import ExportError
    from doomfleet_client.local import ModelFolderError

    try:
        o = read_options(args, ExportOptions)
        t0 = time.monotonic()
        print(f"exporting {args.checkpoint} to {args.out}: ONNX, safetensors, an evaluation of {o.episodes} episodes"
              + (" and a replay" if o.video else "") + " ...", file=sys.stderr, flush=True)
        exported = export(args.checkpoint, args.out, o)
    except (ConfigError, CheckpointError, ExportError, ModelFolderError, OSError, ValueError) as e:
        print(f"cannot export: {e}", file=sys.stderr)
        return 2
    with open(os.path.join(args.out, "results.json")) as fh:
        s = json.load(fh)["summary"]
    print(f"wrote {args.out} in {time.monotonic() - t0:.0f} s: {exported['algo']} ({exported['head']}), "
          f"{s['eval/episodes']} episodes: raw score {s['eval/raw_score_mean']:.2f}, kills {s['eval/kills_mean']:.2f}; "
          f"ONNX within {exported['onnx']['largest_difference_from_torch']:.1g} of torch")
    if o.push:
        try:
            print(f"pushed to {push(args.out, o.push)}")
        except ConfigError as e:
            print(f"cannot push: {e}", file=sys.stderr)
            return 1
    return 0
