"""Message kinds and their schemas (the single source of truth; PROTOCOL.md documents it).

A schema names each metadata field with its type and whether it is required, and each array
with its dtype and symbolic shape. Symbols in shapes are dimension names: a symbol that is also
an integer metadata field must equal that field; other symbols must agree across the arrays of
one message.
"""
from __future__ import annotations

from dataclasses import dataclass, field

PROTOCOL_NAME = "doomfleet"
PROTOCOL_VERSION = 2  # 2: welcome carries the actor settings and a network description with a head

# Types a metadata field may have. "uint" is a non-negative int below 2**63.
META_TYPES = ("uint", "int", "float", "bool", "str", "map", "list")

DTYPES = ("uint8", "int32", "int64", "float32")


@dataclass(frozen=True)
class Limits:
    """Bounds every decoder enforces before allocating anything."""

    max_header_bytes: int = 256 * 1024
    max_arrays: int = 128
    max_ndim: int = 4
    max_array_bytes: int = 64 * 1024 * 1024  # decompressed, per array
    max_message_bytes: int = 128 * 1024 * 1024  # decompressed, all arrays together
    max_str_len: int = 4096
    max_container_len: int = 4096


@dataclass(frozen=True)
class ArraySpec:
    dtype: str
    shape: tuple  # ints and symbol strings
    required: bool = True


@dataclass(frozen=True)
class KindSpec:
    meta: dict  # name -> (type, required)
    arrays: dict = field(default_factory=dict)  # name -> ArraySpec
    # Free-form arrays (weights): any name matching the pattern, this dtype, any shape.
    free_arrays_dtype: str | None = None
    # Open kinds drop metadata fields they do not know (a newer sender's additions) instead of
    # rejecting the message; closed kinds, everything a learner or server reads, reject them.
    open: bool = False


R, O = True, False  # required, optional

KINDS: dict[str, KindSpec] = {
    # actor -> learner (control DEALER -> ROUTER): join the run.
    "hello": KindSpec(meta={
        "actor_id": ("str", R), "host": ("str", R), "pid": ("uint", R), "role": ("str", R),
    }),
    # learner -> actor: what the actor needs to play (protos/settings.py), the network to act
    # with, and where to connect. Open: an older actor ignores fields a newer learner adds.
    "welcome": KindSpec(meta={
        "actor_id": ("str", R), "run_id": ("str", R), "algo": ("str", R),
        "settings": ("map", R), "net": ("map", R), "ports": ("map", R), "version": ("uint", R),
    }, open=True),
    # actor -> learner, about once a second: liveness and counters.
    "heartbeat": KindSpec(meta={
        "actor_id": ("str", R), "frames": ("uint", R), "episodes": ("uint", R),
        "version": ("uint", R), "dropped": ("uint", R), "restarts": ("uint", O),
        "blocked_s": ("float", O), "rejected": ("uint", O),
    }),
    # learner -> actor, answer to hello-less heartbeats and heartbeats.
    "status": KindSpec(meta={
        "registered": ("bool", R), "version": ("uint", R), "epsilon": ("float", R),
        "global_frames": ("uint", R), "stop": ("bool", R),
    }),
    # actor -> learner: send me the current weights (join, or a missed broadcast).
    "weights_request": KindSpec(meta={"actor_id": ("str", R), "have_version": ("uint", R)}),
    # learner -> actors (PUB, or ROUTER reply): a full parameter snapshot.
    "weights": KindSpec(
        meta={
            "version": ("uint", R), "epsilon": ("float", R), "global_frames": ("uint", R),
            "algo": ("str", R), "net": ("map", R),
        },
        free_arrays_dtype="float32",
    ),
    # actor -> learner (PUSH -> PULL): a chunk of consecutive agent steps of one episode.
    "experience": KindSpec(
        meta={
            "actor_id": ("str", R), "episode_id": ("uint", R), "seq": ("uint", R),
            "first": ("bool", R), "terminal": ("bool", R), "truncated": ("bool", R),
            "n_steps": ("uint", R), "policy_version": ("uint", R),
            "frames_played": ("uint", O),  # game frames this chunk's actions advanced
            "episode": ("map", O),  # summary, on the chunk that ends an episode
        },
        arrays={
            "frames": ArraySpec("uint8", ("n_frames", "height", "width")),
            "actions": ArraySpec("int32", ("n_steps",)),
            "rewards": ArraySpec("float32", ("n_steps",)),
            "raw_rewards": ArraySpec("float32", ("n_steps",)),
            # Recurrent policies (A3C): behaviour log-probabilities of the chosen actions and
            # the LSTM state at the chunk's first step.
            "behaviour_logp": ArraySpec("float32", ("n_steps",), required=False),
            "lstm_h": ArraySpec("float32", ("lstm_layers", "lstm_size"), required=False),
            "lstm_c": ArraySpec("float32", ("lstm_layers", "lstm_size"), required=False),
        },
    ),
    # learner -> actor: you may send n more experience chunks (credit-based flow control).
    "credit": KindSpec(meta={"n": ("uint", R)}),
    # any -> peer: the request was rejected.
    "error": KindSpec(meta={"reason": ("str", R), "request_id": ("uint", O)}),
    # -- the policy service (client DEALER -> ROUTER, port P+3 or `doomfleet serve`) --------
    # client -> server: what do you serve?
    "policy_info_request": KindSpec(meta={"request_id": ("uint", R)}),
    # server -> client: the policy, its observation spec and its actions.
    "policy_info": KindSpec(meta={
        "request_id": ("uint", R), "algo": ("str", R), "version": ("uint", R), "net": ("map", R),
        "action_names": ("list", R), "spec": ("map", R), "env": ("map", R), "max_batch": ("uint", R),
    }),
    # client -> server: actions for preprocessed observations (obs, n of them), or for the raw
    # screens of one step of a session (screens: k screens, 3 planar channels or 1 gray).
    "act": KindSpec(
        meta={
            "request_id": ("uint", R),
            "session": ("str", O),  # keeps LSTM state and, for raw screens, the history stack
            "reset": ("bool", O),  # a new episode starts with this request
            "epsilon": ("float", O),  # DQN: exploration (default 0, greedy)
            "greedy": ("bool", O),  # A3C: the most probable action instead of a sample
        },
        arrays={
            "obs": ArraySpec("uint8", ("n", "history", "height", "width"), required=False),
            "screens": ArraySpec("uint8", ("k", "channels", "screen_height", "screen_width"), required=False),
        },
    ),
    # server -> client: one action per observation, with Q-values (DQN) or probabilities and
    # values (A3C); batch = observations in the forward pass that answered it.
    "act_result": KindSpec(
        meta={"request_id": ("uint", R), "version": ("uint", R), "algo": ("str", R), "batch": ("uint", R)},
        arrays={
            "actions": ArraySpec("int32", ("n",)),
            "q": ArraySpec("float32", ("n", "n_actions"), required=False),
            "probs": ArraySpec("float32", ("n", "n_actions"), required=False),
            "value": ArraySpec("float32", ("n",), required=False),
        },
    ),
    # client -> server: forget a session (its next request starts a new episode).
    "session_reset": KindSpec(meta={"request_id": ("uint", R), "session": ("str", R)}),
}
