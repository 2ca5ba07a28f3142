"""`doomfleet export`: every head's ONNX model computes what torch computes on the game's own
stacks and acts the same over a long episode; the folder loads in LocalPolicy, plays through
`evaluate --model` and `play --model`, its card parses with huggingface_hub, and a broken folder
is refused with the file and the fault named. A fresh environment without torch plays the
exported agent. (The networks here are untrained; tests/test_learns.py exports the A3C agent it
trains and checks that it plays as well exported.)"""
import dataclasses
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
import torch
from conftest import run_cmd

from common.acting import acting_for
from common.checkpoint import save
from common.config import Config
from common.files import write_json
from common.networks import build_network
from common.scenario import obs_spec
from doomfleet.export import game_stacks
from doomfleet.onnx_model import export_spec, to_onnx, torch_outputs
from doomfleet_client import LocalPolicy, ModelFolderError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HEADS = {"q": {}, "dueling": {"normalize_input": True}, "lstm_actor_critic": {"lstm_size": 64, "normalize_input": True}}
ALGO = {"q": "dqn", "dueling": "dqn", "lstm_actor_critic": "a3c"}


def a_run(tmp_path, head: str, scenario: str = "deathmatch", seed: int = 3, **env) -> tuple:
    """A run directory holding a checkpoint of an untrained network of `head` (the learner's
    checkpoint format) and its config.json; (run_dir, net, model)."""
    cfg = Config()
    cfg.env = dataclasses.replace(cfg.env, scenario=scenario, **env)
    spec = obs_spec(cfg.env)
    net = {"arch": "mnih2013", "head": head, "history": spec.history, "height": spec.height, "width": spec.width,
           "n_actions": spec.n_actions, **HEADS[head]}
    torch.manual_seed(seed)
    model = build_network(net).eval()
    with torch.no_grad():
        for m in model.modules():
            if hasattr(m, "var") and hasattr(m, "mean"):  # statistics of a trained InputNorm, not its neutral start
                m.mean.uniform_(0.1, 0.5)
                m.var.uniform_(0.01, 0.1)
            if isinstance(m, torch.nn.Linear) and m.out_features == net["n_actions"]:
                m.weight.mul_(30.0)  # outputs that follow the input, as a trained head's do: an untrained
                m.bias.zero_()  # one's action barely changes with the screen
    run_dir = tmp_path / f"{scenario}__{ALGO[head]}__{head}"
    run_dir.mkdir()
    write_json(str(run_dir / "config.json"), cfg.to_dict())
    save(str(run_dir / "checkpoints"), "final.pt", {
        "algo": {"net": model.state_dict()}, "policy_key": "net", "net": net, "algo_name": ALGO[head],
        "counters": {"version": 7, "observations": 1234, "updates": 56}, "run_id": f"test-{head}"})
    return str(run_dir), net, model, cfg


def export_cmd(run_dir: str, out: str, *flags, timeout: int = 300):
    return run_cmd([sys.executable, "-m", "doomfleet.cli", "export", run_dir, out, *flags], timeout=timeout)


@pytest.mark.parametrize("head", list(HEADS))
def test_every_head_equals_torch_on_deathmatch_stacks_and_acts_alike_for_1000_steps(tmp_path, head):
    from actor.env import DoomEnv

    run_dir, net, model, cfg = a_run(tmp_path, head)
    spec = export_spec(net)
    folder = tmp_path / "out"
    folder.mkdir()
    with open(folder / "model.onnx", "wb") as fh:
        fh.write(to_onnx(model, net, spec))
    sizes = [{"name": n, "size": HEADS[head]["lstm_size"]} for n in spec["state"]]
    write_json(str(folder / "config.json"), {
        "format": "doomfleet-export", "format_version": 1, "acting": spec["acting"], "state": sizes,
        "obs": {k: net[k] for k in ("history", "height", "width")}, "outputs": list(spec["outputs"]),
        "n_actions": net["n_actions"], "action_names": [f"a{i}" for i in range(net["n_actions"])],
        "env": dataclasses.asdict(cfg.env), "eval_epsilon": 0.0})
    local = LocalPolicy(str(folder))
    stacks = game_stacks(cfg.env, 48, seed=11)  # the thesis's DeathMatch preprocessing
    rng = np.random.default_rng(0)
    for state in [None] + ([[rng.standard_normal((48, 64)).astype(np.float32) for _ in sizes]] if sizes else []):
        want, got = torch_outputs(model, spec, stacks, state), local.outputs(stacks, state)
        for k in want:
            np.testing.assert_allclose(got[k], want[k], rtol=0, atol=1e-5, err_msg=k)

    # greedy play, 1,000 steps both ways from the same game seed: the same actions
    def actions(act) -> list:
        env = DoomEnv(cfg.env, 5, evaluation=True)
        try:
            out, stack, done = [], env.reset(), True
            while len(out) < 1000:
                a = act(stack, new_episode=done)
                out.append(a)
                r = env.step(a)
                done = r.terminal or r.truncated
                stack = env.reset() if done else env.stack
            return out
        finally:
            env.close()

    rule = acting_for(net, 0, model)
    held = {}

    def by_torch(stack, new_episode):
        if new_episode:
            held["state"] = rule.initial_state(1)
        step = rule.step(stack[None], held["state"], epsilon=0.0, greedy=np.array([True]))
        held["state"] = step.state
        return int(step.actions[0])

    def by_onnx(stack, new_episode):
        if new_episode:
            held["session"] = local.session()
        return held["session"].act(stack, greedy=True)["action"]

    a, b = actions(by_torch), actions(by_onnx)
    first = next((i for i, (x, y) in enumerate(zip(a, b)) if x != y), None)
    assert first is None, f"the actions part at step {first} of 1000"
    assert len(set(a)) > 1  # an untrained network that always chose one action would prove little


def test_the_export_command_writes_a_folder_that_loads_plays_and_is_described(tmp_path):
    run_dir, net, model, _ = a_run(tmp_path, "lstm_actor_critic", scenario="basic", max_episode_frames=200)
    out = str(tmp_path / "agent")
    r = export_cmd(run_dir, out, "--episodes", "3")
    assert r.returncode == 0, r.stderr[-3000:]
    assert "ONNX within" in r.stdout and "3 episodes" in r.stdout
    for name in ("model.onnx", "model.safetensors", "config.json", "run_config.json", "results.json", "README.md",
                 "replay.mp4"):
        assert os.path.getsize(os.path.join(out, name)) > 0, name
    cfg = json.load(open(os.path.join(out, "config.json")))
    assert cfg["onnx"]["largest_difference_from_torch"] <= 1e-5
    assert cfg["env"]["scenario"] == "basic" and cfg["state"] == [{"name": "h", "size": 64}, {"name": "c", "size": 64}]
    assert cfg["weights_version"] == 7 and cfg["observations"] == 1234
    import onnx

    onnx.checker.check_model(os.path.join(out, "model.onnx"))
    # the safetensors weights load back into doomfleet's network, equal to the checkpoint's
    from doomfleet.onnx_model import load_safetensors

    back = build_network(net)
    back.load_state_dict(load_safetensors(os.path.join(out, "model.safetensors")))
    for k, v in model.state_dict().items():
        assert torch.equal(back.state_dict()[k], v), k
    # the card's metadata as the Hub reads it: the task, the scenario, mean ± std of the game's reward
    from huggingface_hub import ModelCard

    results = json.load(open(os.path.join(out, "results.json")))
    raw = [e["raw_score"] for e in results["episodes"]]
    card = ModelCard.load(os.path.join(out, "README.md"))
    assert card.data.library_name == "doomfleet"
    first = card.data.eval_results[0]
    assert (first.task_type, first.dataset_name, first.metric_type) == ("reinforcement-learning", "basic", "mean_reward")
    assert first.metric_value == f"{np.mean(raw):.2f} +/- {np.std(raw):.2f}"
    # played by `evaluate --model` and `play --model`: the evaluation's figures again, on its seeds
    r = run_cmd([sys.executable, "-m", "doomfleet.cli", "evaluate", "--model", out, "--episodes", "3",
                 "--out", str(tmp_path / "again.json")], timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    again = json.load(open(tmp_path / "again.json"))
    assert [e["raw_score"] for e in again["episodes"]] == raw
    r = run_cmd([sys.executable, "-m", "doomfleet.cli", "play", "--model", out, "--episodes", "1"], timeout=120)
    assert r.returncode == 0 and "mean score" in r.stdout, r.stderr[-2000:]
    # exported again over the first: replaced whole; --push without a token says so and keeps the folder
    env = dict(os.environ, HF_HOME=str(tmp_path / "hf"), HF_TOKEN="")
    r = subprocess.run([sys.executable, "-m", "doomfleet.cli", "export", run_dir, out, "--episodes", "1", "--video",
                        "false", "--push", "someone/agent"], capture_output=True, text=True, timeout=300, env=env)
    assert r.returncode == 1 and "no Hugging Face token" in r.stderr, r.stderr[-2000:]
    assert not os.path.exists(os.path.join(out, "replay.mp4"))  # the new export, not the old one beside it
    assert len(json.load(open(os.path.join(out, "results.json")))["episodes"]) == 1
    assert [p for p in os.listdir(tmp_path) if p.startswith(".agent")] == []  # no half folder left


def test_a_broken_or_mismatched_folder_is_refused_naming_the_file(tmp_path):
    run_dir, net, model, _ = a_run(tmp_path, "q", scenario="basic", max_episode_frames=100)
    out = tmp_path / "agent"
    r = export_cmd(run_dir, str(out), "--episodes", "1", "--video", "false")
    assert r.returncode == 0, r.stderr[-3000:]
    LocalPolicy(str(out))  # whole, it loads

    def refused(match: str):
        with pytest.raises(ModelFolderError, match=match):
            LocalPolicy(str(out))

    onnx_bytes = (out / "model.onnx").read_bytes()
    (out / "model.onnx").write_bytes(onnx_bytes[: len(onnx_bytes) // 2])
    refused(r"model\.onnx is not a model onnxruntime can load")
    (out / "model.onnx").unlink()
    refused(r"model\.onnx is missing")
    (out / "model.onnx").write_bytes(onnx_bytes)
    good = json.loads((out / "config.json").read_text())
    taller = dict(good["obs"], height=good["obs"]["height"] * 2)
    for change, match in (({"obs": taller}, r"takes observations of .* config\.json says"),
                          ({"acting": "argmax"}, r"config\.json: acting must be one of"),
                          ({"outputs": ["logits", "value"]}, r"model\.onnx takes .* config\.json says"),
                          ({"action_names": ["one"]}, r"config\.json: n_actions must be"),
                          ({"format_version": 99}, r"config\.json has export format version 99"),
                          ({"env": dict(good["env"], history=0)}, r"config\.json: .*history")):
        (out / "config.json").write_text(json.dumps({**good, **change}))
        refused(match)
    (out / "config.json").write_text("{not json")
    refused(r"config\.json is not readable JSON")
    (out / "config.json").unlink()
    refused(r"config\.json is missing")
    r = export_cmd(run_dir, str(tmp_path), "--episodes", "1")  # a folder of other files is not overwritten
    assert r.returncode == 2 and "not an export" in r.stderr, r.stderr[-2000:]


def test_local_policy_plays_in_a_fresh_environment_without_torch(tmp_path):
    """pip install of the light client alone (no torch), then an exported agent plays basic
    through ViZDoom there, the episode of its own evaluation to the point."""
    run_dir, _, _, _ = a_run(tmp_path, "lstm_actor_critic", scenario="basic", max_episode_frames=300)
    out = str(tmp_path / "agent")
    r = export_cmd(run_dir, out, "--episodes", "2", "--video", "false")
    assert r.returncode == 0, r.stderr[-3000:]
    venv, src = tmp_path / "venv", tmp_path / "src"  # the project built from a copy: no build/ left in the checkout
    skip = (".*", "runs", "studies", "docs", "tests", "deploy", "build", "*.egg-info", "_vizdoom*", "__pycache__")
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(*skip))
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=120)
    pip = [str(venv / "bin" / "python"), "-m", "pip", "install", "-q", "--disable-pip-version-check"]
    for cmd in ([*pip, "--no-deps", str(src)],
                [*pip, "-r", os.path.join(ROOT, "doomfleet_client", "requirements-local.txt"), "vizdoom"]):
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr[-3000:]
    results = json.load(open(os.path.join(out, "results.json")))
    script = f"""
import importlib.util, json, sys
assert importlib.util.find_spec("torch") is None, "torch is installed here"
from actor.env import DoomEnv
from doomfleet_client import LocalPolicy
policy = LocalPolicy({out!r}, seed={results['seed']})
env = DoomEnv(policy.env, {results['seed']}, evaluation=True)
stack, score = env.reset(), 0.0
with policy.session() as s:
    while True:
        r = env.step(s.act(stack, epsilon={results['epsilon']})["action"])
        if r.terminal or r.truncated:
            break
        stack = env.stack
print(json.dumps({{"raw_score": env.episode_raw_score, "torch": "torch" in sys.modules}}))
"""
    r = subprocess.run([str(venv / "bin" / "python"), "-c", script], capture_output=True, text=True, timeout=300,
                       cwd=str(tmp_path))
    assert r.returncode == 0, r.stderr[-3000:]
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert not got["torch"]
    assert got["raw_score"] == results["episodes"][0]["raw_score"]  # the same game, the same policy, the same draws
