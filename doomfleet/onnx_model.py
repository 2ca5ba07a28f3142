"""A network as `doomfleet export` writes it: the acting network in ONNX (a uint8 stack in, scaled
inside as in the trunk; the outputs the head's acting rule names; a recurrent head's state in and
out), its weights in safetensors, and the check that onnxruntime computes what torch computes.

The acting rule of a head declares its export (`export` on the rule, common/acting.py), so no
module here knows the algorithms: a feed-forward head's network is `model(obs)`, a recurrent one
is stepped once, `model(obs[None], state)`, as the actors step it.

The graph is traced by torch's TorchScript exporter: it needs onnx alone (torch's newer exporter
pulls in onnxscript) and writes these few convolutions, linear layers and an LSTM cell in a
fraction of a second; the outputs it gives are checked against torch's on every export.
"""
from __future__ import annotations

import io
import warnings

import numpy as np
import torch
from torch import nn

from common.acting import rule_of

OPSET = 17
TOLERANCE = 1e-5  # the largest difference from torch's outputs an export may show


class ExportError(ValueError):
    """A network that cannot be exported, or whose export does not compute what torch does."""


def export_spec(net: dict) -> dict:
    """The head's acting rule's export declaration: {"acting", "outputs", "state"}."""
    spec = getattr(rule_of(net), "export", None)
    if not isinstance(spec, dict) or spec.get("acting") not in ("epsilon_greedy", "softmax"):
        raise ExportError(f"the head {net.get('head')!r} declares no export (an `export` on its acting rule, "
                          "common/acting.py): it cannot be written to ONNX")
    return {"acting": spec["acting"], "outputs": tuple(spec["outputs"]), "state": tuple(spec.get("state", ()))}


class _FeedForward(nn.Module):
    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model

    def forward(self, obs):
        out = self.model(obs)
        return out if isinstance(out, tuple) else (out,)


class _OneStep(nn.Module):
    """A recurrent network stepped once for a batch: obs (B, history, H, W), then the state's
    parts, each (B, size) -> its outputs, each (B, ...), then the state after the step."""

    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model

    def forward(self, obs, *state):
        *outs, new_state = self.model(obs[None], tuple(state))
        return (*(o[0] for o in outs), *new_state)


def state_sizes(model: nn.Module, parts: tuple) -> list:
    """[(name, size)] of a recurrent model's state (its initial_state(1))."""
    init = model.initial_state(1)
    return [(name, int(t.shape[1])) for name, t in zip(parts, init)]


def names(spec: dict) -> tuple[list, list]:
    """(input names, output names) of the graph."""
    return ["obs", *spec["state"]], [*spec["outputs"], *(f"{s}_next" for s in spec["state"])]


def to_onnx(model: nn.Module, net: dict, spec: dict) -> bytes:
    """The ONNX model of `model` (in eval mode, on the CPU), batch dimension dynamic."""
    model = model.eval().cpu()
    example = torch.zeros(2, net["history"], net["height"], net["width"], dtype=torch.uint8)
    args: tuple = (example,)
    wrapper = _FeedForward(model)
    if spec["state"]:
        wrapper = _OneStep(model)
        args += tuple(torch.zeros(2, size) for _, size in state_sizes(model, spec["state"]))
    inputs, outputs = names(spec)
    buf = io.BytesIO()
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")  # the TorchScript exporter's deprecation notice (the docstring says why)
        torch.onnx.export(wrapper, args, buf, dynamo=False, input_names=inputs, output_names=outputs,
                          dynamic_axes={k: {0: "batch"} for k in inputs + outputs}, opset_version=OPSET,
                          do_constant_folding=True)
    return buf.getvalue()


def torch_outputs(model: nn.Module, spec: dict, obs: np.ndarray, state: list | None = None) -> dict:
    """What the ONNX graph should give, by output name, computed by torch."""
    model = model.eval().cpu()
    wrapper = _OneStep(model) if spec["state"] else _FeedForward(model)
    args = [torch.from_numpy(obs)]
    if spec["state"]:
        args += [torch.from_numpy(np.asarray(s, np.float32)) for s in state] if state is not None else \
            [torch.zeros(len(obs), size) for _, size in state_sizes(model, spec["state"])]
    with torch.no_grad():
        got = wrapper(*args)
    return {name: t.numpy() for name, t in zip(names(spec)[1], got)}


def largest_difference(a: dict, b: dict) -> float:
    return max(float(np.abs(np.asarray(a[k], np.float64) - np.asarray(b[k], np.float64)).max()) for k in a)


def save_safetensors(model: nn.Module, path: str, metadata: dict) -> None:
    """The network's state dict (parameters and buffers) as safetensors: no pickle."""
    from safetensors.torch import save_file

    save_file({k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}, path,
              metadata={k: str(v) for k, v in metadata.items()})


def load_safetensors(path: str) -> dict:
    """A state dict from model.safetensors, for common.networks.build_network's network."""
    from safetensors.torch import load_file

    return load_file(path)
