"""LocalPolicy: an agent exported by `doomfleet export` (model.onnx and config.json), run here
with onnxruntime, behind PolicyClient's interface (`info`, `act`, `act_batch`, `session()`). It
needs numpy and onnxruntime, and of doomfleet only its light modules (the preprocessing and the
sessions' stacks, which the policy service uses too): no torch, no ViZDoom, no server.

    from doomfleet_client import LocalPolicy

    policy = LocalPolicy("OUT/")            # the folder `doomfleet export CHECKPOINT OUT/` wrote
    policy.act(stack)                       # {"action", "q"} or {"action", "probs", "value"}
    with policy.session() as s:             # an episode: the LSTM state, raw screens stacked
        s.act(game.get_state().screen_buffer)

Acting follows the exported head's rule as `config.json` names it: `epsilon_greedy` over
Q-values (epsilon as given, 0 by default), or `softmax`: a sample of the policy (the most
probable action with greedy=True). Each LocalPolicy draws from a random stream of its own seed.
"""
from __future__ import annotations

import json
import os
import time
import uuid

import numpy as np

from common.config import EnvConfig, from_known_fields
from common.section import ConfigError
from doomfleet_client.client import _uint8, planar_screens
from serving.sessions import Session as _Stacks

FORMAT = "doomfleet-export"
FORMAT_VERSION = 1
FILES = ("config.json", "model.onnx")  # what LocalPolicy needs of the folder (export writes more)
RULES = ("epsilon_greedy", "softmax")


class ModelFolderError(ValueError):
    """An exported folder that cannot be used: the message names the file and what is wrong."""


def read_export_config(folder: str) -> dict:
    """config.json of an exported folder, checked: its format, the fields a player needs and
    their types. ModelFolderError names what is wrong."""
    path = os.path.join(folder, "config.json")
    if not os.path.isdir(folder):
        raise ModelFolderError(f"{folder} is not a folder (give the one `doomfleet export` wrote)")
    try:
        with open(path) as fh:
            cfg = json.load(fh)
    except FileNotFoundError:
        raise ModelFolderError(f"{path} is missing: is {folder} a folder `doomfleet export` wrote?") from None
    except (OSError, ValueError) as e:
        raise ModelFolderError(f"{path} is not readable JSON ({e})") from None
    if not isinstance(cfg, dict) or cfg.get("format") != FORMAT:
        raise ModelFolderError(f"{path} is not a doomfleet export (its format is "
                               f"{cfg.get('format') if isinstance(cfg, dict) else type(cfg).__name__!r:.60})")
    if cfg.get("format_version") != FORMAT_VERSION:
        raise ModelFolderError(f"{path} has export format version {cfg.get('format_version')!r:.20}; this doomfleet "
                               f"reads version {FORMAT_VERSION}")
    obs, rule = cfg.get("obs"), cfg.get("acting")
    if not isinstance(obs, dict) or not all(type(obs.get(k)) is int and 0 < obs[k] < 8192
                                            for k in ("history", "height", "width")):
        raise ModelFolderError(f"{path}: obs must give history, height and width as positive integers")
    if rule not in RULES:
        raise ModelFolderError(f"{path}: acting must be one of {', '.join(RULES)}, not {rule!r:.40}")
    names, n = cfg.get("action_names"), cfg.get("n_actions")
    if type(n) is not int or n < 1 or not isinstance(names, list) or len(names) != n:
        raise ModelFolderError(f"{path}: n_actions must be a positive integer and action_names a list of as many")
    state = cfg.get("state") or []
    if rule == "softmax" and state and (not isinstance(state, list) or not all(
            isinstance(s, dict) and type(s.get("size")) is int and s["size"] > 0 for s in state)):
        raise ModelFolderError(f"{path}: state must list the recurrent inputs with their sizes")
    try:
        cfg["env_config"] = from_known_fields(EnvConfig, cfg.get("env") or {}, "config.json env.")[0]
    except ConfigError as e:
        raise ModelFolderError(f"{path}: {e}") from None
    return cfg


def _session(path: str, threads: int):
    try:
        import onnxruntime as ort
    except ImportError:
        raise ModelFolderError("LocalPolicy needs onnxruntime: pip install onnxruntime") from None
    opts = ort.SessionOptions()
    opts.intra_op_num_threads, opts.inter_op_num_threads = threads, 1
    opts.log_severity_level = 3  # errors only: its warnings are about graph optimisations
    try:
        return ort.InferenceSession(path, opts, providers=["CPUExecutionProvider"])
    except FileNotFoundError:
        raise ModelFolderError(f"{path} is missing: export the agent again (`doomfleet export`)") from None
    except Exception as e:  # onnxruntime raises its own kinds for a truncated or foreign file
        if not os.path.isfile(path):
            raise ModelFolderError(f"{path} is missing: export the agent again (`doomfleet export`)") from None
        raise ModelFolderError(f"{path} is not a model onnxruntime can load ({type(e).__name__}: "
                               f"{str(e).splitlines()[0][:200]})") from None


class LocalPolicy:
    def __init__(self, folder: str, seed: int = 0, threads: int = 1):
        """folder: what `doomfleet export` wrote; seed: the random stream of exploration and
        sampling; threads: onnxruntime's threads for one forward pass."""
        self.folder = folder
        self.config = cfg = read_export_config(folder)
        self.env: EnvConfig = cfg["env_config"]
        self.rule, self.n_actions = cfg["acting"], cfg["n_actions"]
        obs = cfg["obs"]
        self.shape = (obs["history"], obs["height"], obs["width"])
        self.state_sizes = [s["size"] for s in cfg.get("state") or []]
        self._ort = _session(os.path.join(folder, "model.onnx"), threads)
        self._check_graph()
        self._out_names = [o.name for o in self._ort.get_outputs()]  # read once: each act uses them
        self._state_names = [s["name"] for s in cfg.get("state") or []]
        self._rng = np.random.default_rng(seed)
        self.answered = 0

    def _check_graph(self) -> None:
        """The model's inputs and outputs are the ones config.json describes."""
        path = os.path.join(self.folder, "model.onnx")
        inputs = {i.name: i for i in self._ort.get_inputs()}
        outputs = [o.name for o in self._ort.get_outputs()]
        want_in = ["obs"] + [s["name"] for s in self.config.get("state") or []]
        want_out = list(self.config.get("outputs") or [])
        if sorted(inputs) != sorted(want_in) or outputs[:len(want_out)] != want_out:
            raise ModelFolderError(f"{path} takes {sorted(inputs)} and gives {outputs}; config.json says {want_in} "
                                   f"and {want_out}: the two files are from different exports")
        got = list(inputs["obs"].shape)[1:]
        if got != list(self.shape) or inputs["obs"].type != "tensor(uint8)":
            raise ModelFolderError(f"{path} takes observations of {inputs['obs'].type} {got}; config.json says uint8 "
                                   f"{list(self.shape)}: the two files are from different exports")

    # -- PolicyClient's interface ------------------------------------------------------------
    def info(self) -> dict:
        """What PolicyClient.info() says of a served policy, for this exported one."""
        c, e = self.config, self.env
        history, height, width = self.shape
        return {"algo": c.get("algo"), "version": c.get("weights_version", 0), "net": c.get("net"),
                "action_names": list(c["action_names"]),
                "spec": {"history": history, "height": height, "width": width,
                         "frames_per_step": min(e.action_repeat, history), "n_actions": self.n_actions,
                         "screen_height": height * e.downsample, "screen_width": width * e.downsample},
                "env": c.get("env"), "max_batch": None}

    def act(self, obs: np.ndarray, epsilon: float = 0.0, greedy: bool = False) -> dict:
        """The action for one preprocessed (history, h, w) uint8 stack; a recurrent policy
        starts from a fresh state (a session carries it)."""
        return self.act_batch(np.asarray(obs)[None], epsilon, greedy)[0]

    def act_batch(self, obs: np.ndarray, epsilon: float = 0.0, greedy: bool = False) -> list:
        obs = self._stacks(obs)
        results, _ = self._step(obs, None, epsilon, greedy)
        return results

    def session(self, name: str | None = None) -> "LocalSession":
        return LocalSession(self, name or uuid.uuid4().hex)

    def reset(self, session) -> None:
        if isinstance(session, LocalSession):
            session.reset()

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- one forward pass --------------------------------------------------------------------
    def _stacks(self, obs) -> np.ndarray:
        obs = _uint8(obs, 4, "observations (n, history, h, w)")
        if obs.shape[1:] != self.shape:
            raise ValueError(f"observations must be (n, {', '.join(map(str, self.shape))}), got {obs.shape}")
        return obs

    def outputs(self, obs: np.ndarray, state: list | None = None) -> dict:
        """The network's outputs by name for stacks (n, history, h, w) uint8 and, for a
        recurrent policy, its state (a list of (n, size) float32 arrays; None: fresh)."""
        feed = {"obs": obs}
        if self.state_sizes:
            state = state or [np.zeros((len(obs), k), np.float32) for k in self.state_sizes]
            feed.update({name: np.asarray(v, np.float32) for name, v in zip(self._state_names, state)})
        return dict(zip(self._out_names, self._ort.run(None, feed)))

    def _step(self, obs: np.ndarray, state, epsilon: float, greedy: bool) -> tuple[list, list | None]:
        out = self.outputs(obs, state)
        n = len(obs)
        if self.rule == "epsilon_greedy":
            q = out["q"].astype(np.float32)
            actions = q.argmax(1)
            explore = self._rng.random(n) < float(epsilon)
            if explore.any():
                actions[explore] = self._rng.integers(self.n_actions, size=int(explore.sum()))
            extra = [{"q": q[i]} for i in range(n)]
        else:
            logits = out["logits"].astype(np.float64)
            logits -= logits.max(1, keepdims=True)
            probs = np.exp(logits)
            probs /= probs.sum(1, keepdims=True)
            if greedy:
                actions = probs.argmax(1)
            else:  # one uniform draw per stack against the cumulative probabilities
                u = self._rng.random((n, 1))
                actions = np.minimum((probs.cumsum(1) < u).sum(1), self.n_actions - 1)
            value = out.get("value")
            extra = [{"probs": probs[i].astype(np.float32), "value": float(value[i]) if value is not None else None}
                     for i in range(n)]
        self.answered += n
        version = self.config.get("weights_version", 0)
        new_state = [out[name + "_next"] for name in self._state_names] or None
        return [{"action": int(actions[i]), "version": version, "batch": n, **extra[i]} for i in range(n)], new_state


class LocalSession:
    """One episode stream, as a policy service's session: the recurrent state, and for raw
    screens the preprocessing and the history stack (serving/sessions.py's, so an exported
    agent sees what a served one sees)."""

    def __init__(self, policy: LocalPolicy, name: str):
        self.policy, self.name = policy, name
        self._stacks = _Stacks(seen=time.monotonic())
        self._state = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.reset()

    def reset(self) -> None:
        """A new episode: a fresh state and an empty stack."""
        self._stacks.restart()
        self._state = None

    def act(self, screens_or_obs: np.ndarray, epsilon: float = 0.0, greedy: bool = False) -> dict:
        """Raw ViZDoom screens (CRCGCB (3, H, W), RGB24 (H, W, 3), GRAY8 (H, W), or a step's
        list of them), preprocessed and pushed onto the stack; or a preprocessed (history, h, w)
        stack, taken as it is."""
        p = self.policy
        x = np.asarray(screens_or_obs)
        if x.shape == p.shape:
            stack = _uint8(x, 3, "an observation")
        else:
            stack = self._stacks.push_screens(planar_screens(x), p.env, p.shape[0])
            if stack.shape != p.shape:
                self.reset()
                raise ValueError(f"screens of {x.shape} make stacks of {stack.shape}, not {p.shape}: give the game's "
                                 f"screens at {p.env.screen} (config.json's env)")
        results, self._state = p._step(stack[None], self._state, epsilon, greedy)
        return results[0]
