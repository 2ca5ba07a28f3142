"""Message kinds and their schemas (the single source of truth; PROTOCOL.md documents it).

A schema names each metadata field with its type and whether it is required, and each array
with its dtype and symbolic shape. Symbols in shapes are dimension names: a symbol that is also
an integer metadata field must equal that field; other symbols must agree across the arrays of
one message.
"""
from __future__ import annotations

from dataclasses import dataclass, field

PROTOCOL_NAME = "doomfleet"
PROTOCOL_VERSION = 3  # 3: numbered chunks and absolute credit grants; errors with a tag, a detail and what was rejected
# 2: welcome carries the actor settings and a network description with a head. Still read, and
# answered in kind (see older()), for one release.
ACCEPTED_VERSIONS = (2, 3)

# Types a metadata field may have. "uint" is a non-negative int below 2**64 (msgpack's uint64).
META_TYPES = ("uint", "int", "float", "bool", "str", "id", "map", "list")
# "id": an actor id, which is also its DEALER socket's identity: 1 to 255 UTF-8 bytes (ZeroMQ's
# limit), so that every reply to it can be routed.
MAX_ID_BYTES = 255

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
        "actor_id": ("id", R), "host": ("str", R), "pid": ("uint", R), "role": ("str", R),
        "next_chunk": ("uint", R),  # the number the actor's next experience chunk will carry
    }),
    # learner -> actor: what the actor needs to play (protos/settings.py), the network to act
    # with, and where to connect. Open: an older actor ignores fields a newer learner adds.
    "welcome": KindSpec(meta={
        "actor_id": ("id", R), "run_id": ("str", R), "algo": ("str", R),
        "settings": ("map", R), "net": ("map", R), "ports": ("map", R), "version": ("uint", R),
        "credit_upto": ("uint", O),  # experience chunks numbered below this may be sent
        "redirect": ("str", O),  # a learner group's rank 0: join the rank at this address instead (an actor that does not know it stays)
    }, open=True),
    # actor -> learner, about once a second: liveness and counters.
    "heartbeat": KindSpec(meta={
        "actor_id": ("id", R), "frames": ("uint", R), "episodes": ("uint", R),
        "version": ("uint", R), "dropped": ("uint", R), "restarts": ("uint", O),
        "blocked_s": ("float", O), "rejected": ("uint", O),
    }),
    # learner -> actor, answer to hello-less heartbeats and heartbeats.
    "status": KindSpec(meta={
        "registered": ("bool", R), "version": ("uint", R), "epsilon": ("float", R),
        "global_frames": ("uint", R), "stop": ("bool", R),
        "credit_upto": ("uint", R),  # the actor's current grant (repairs a lost credit)
    }),
    # actor -> learner: send me the current weights (join, or a missed broadcast).
    "weights_request": KindSpec(meta={"actor_id": ("id", R), "have_version": ("uint", R)}),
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
            "actor_id": ("id", R), "episode_id": ("uint", R), "seq": ("uint", R),
            "first": ("bool", R), "terminal": ("bool", R), "truncated": ("bool", R),
            "n_steps": ("uint", R), "policy_version": ("uint", R),
            "chunk": ("uint", R),  # 0, 1, 2, ... over the actor's life, for flow control
            "game": ("uint", O),  # which of the actor's games (settings.games) plays the episode; absent = 0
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
            # Ape-X (--dqn.actor_priorities): each step's first replay priority, the actor's
            # own one-step TD error, finite and >= 0.
            "priorities": ArraySpec("float32", ("n_steps",), required=False),
        },
    ),
    # learner -> actor: you may send experience chunks numbered below `upto` (credit-based
    # flow control; absolute, so a repeated or lost credit does no harm).
    "credit": KindSpec(meta={"upto": ("uint", R)}),
    # any -> peer: a message was rejected. `reason` is a tag of REASONS, `detail` says more;
    # the rest name what was rejected, as far as it could be read.
    "error": KindSpec(meta={
        "reason": ("str", R), "detail": ("str", R), "request_id": ("uint", O), "kind": ("str", O),
        "chunk": ("uint", O), "episode_id": ("uint", O), "seq": ("uint", O),
    }),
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


# -- version 2, read and answered for one release ------------------------------------------
# What version 3 added to each kind; a version-2 message has none of it.
ADDED_IN_3 = {
    "hello": ("next_chunk",), "welcome": ("credit_upto",), "status": ("credit_upto",), "experience": ("chunk", "game"),
    "credit": ("upto",), "error": ("detail", "kind", "chunk", "episode_id", "seq"),
}


def _version2_kinds() -> dict:
    out = {}
    for kind, spec in KINDS.items():
        meta = {k: v for k, v in spec.meta.items() if k not in ADDED_IN_3.get(kind, ())}
        if kind == "credit":
            meta = {"n": ("uint", R)}  # version 2: n more chunks may be sent
        out[kind] = KindSpec(meta, spec.arrays, spec.free_arrays_dtype, spec.open)
    return out


KINDS_BY_VERSION = {3: KINDS, 2: _version2_kinds()}


def older(kind: str, meta: dict, version: int) -> dict:
    """A version-3 message's fields as `version` says them (what a learner or policy service
    answers a peer that spoke it)."""
    if version == PROTOCOL_VERSION:
        return meta
    out = {k: v for k, v in meta.items() if k not in ADDED_IN_3.get(kind, ())}
    if kind == "credit":
        out["n"] = 1  # one credit per chunk read
    elif kind == "error":
        out["reason"] = f"{meta['reason']}: {meta.get('detail', '')}"[:500]
    return out


def newer(kind: str, meta: dict, version: int) -> dict:
    """A version-2 message's fields as version 3 has them (None where 2 had nothing)."""
    if version == PROTOCOL_VERSION:
        return meta
    out = dict(meta)
    if kind == "error":
        tag, _, detail = meta["reason"].partition(": ")
        out.update(reason=tag, detail=detail)
    return out


# -- reason tags -----------------------------------------------------------------------------
# Every reason a message is rejected for: what causes it, and where the sender hears of it.
# PROTOCOL.md's table is this one; a test keeps code, table and document in step.
ANY, CONTROL, POLICY, ACTOR = "any", "control", "policy", "actor"
REASONS = {
    # decoding (protos/codec.py): any socket
    "empty": ("no frames, or a ROUTER message with nothing after the identity", ANY),
    "bad_frame": ("a frame that is not bytes", ANY),
    "bad_header": ("frame 0 is not msgpack, not a map with string keys, or not a doomfleet header; a meta that "
                   "is not a map", ANY),
    "oversized": ("the header over 256 KiB, or an array or the message over the socket's byte limit", ANY),
    "wrong_version": ("`v` is not a version this side reads, or a chunk in another version than its actor's hello",
                      ANY),
    "unknown_kind": ("`kind` is not a kind of that version", ANY),
    "unexpected_kind": ("a kind this socket does not take", ANY),
    "missing_field": ("a required field is absent (also: raw screens without a session)", ANY),
    "unknown_field": ("a field the kind does not have (closed kinds)", ANY),
    "bad_field": ("a field of the wrong type or range, a map or list nested over 8 deep, with a key that is not "
                  "a string, an extension type, a string or container over 4,096 long; n_steps outside 1..steps_per_message, "
                  "terminal and truncated together, a hello whose role is not actor", ANY),
    "bad_array": ("an array descriptor that is not [name, dtype, shape, codec], a bad or repeated name, "
                  "over 128 arrays", ANY),
    "bad_dtype": ("a dtype not listed, or not the one the kind's array has", ANY),
    "bad_shape": ("a shape with over 4 dimensions, or that does not fit the kind or the run", ANY),
    "bad_codec": ("a codec other than raw or lz4, or lz4 on an empty array", ANY),
    "missing_array": ("a required array is absent: one the kind requires, one the learner's algorithm lists in "
                      "settings.arrays, an act request with neither obs nor screens", ANY),
    "unknown_array": ("an array the kind does not have, or one the learner's algorithm does not list in "
                      "settings.arrays", ANY),
    "frame_count": ("a different number of array frames than descriptors", ANY),
    "bad_payload": ("an lz4 block that does not decompress to the declared size, or a raw frame of the wrong size",
                    ANY),
    # the learner (control and experience)
    "bad_identity": ("a control message whose actor_id is not its DEALER identity", CONTROL),
    "wrong_peer": ("with CURVE: a hello or chunk for an actor id registered by another key", CONTROL),
    "unregistered": ("a chunk or weights_request for an actor id that has not sent a hello to this learner (with "
                     "CURVE: from this key)", CONTROL),
    "over_window": ("a chunk numbered at or above the credit the learner granted", CONTROL),
    "repeated_chunk": ("a chunk numbered at or below one already read from its actor (numbers are never reused)",
                       CONTROL),
    "bad_sequence": ("a chunk that does not continue its stream's open episode (first with seq not 0)", CONTROL),
    "bad_game": ("a chunk whose `game` is not below the run's settings.games", CONTROL),
    "bad_value": ("an action outside [0, n_actions), a non-finite reward or LSTM state, behaviour_logp over 0, "
                  "a priority that is negative or not finite, an epsilon outside [0, 1]", ANY),
    # the policy service
    "no_weights": ("an act request before the service holds any weights", POLICY),
    # the actor, of what the learner sends (counted, reported in heartbeats as `rejected`)
    "bad_settings": ("a welcome whose settings this actor cannot act on (the actor exits with code 2)", ACTOR),
    "wrong_network": ("weights for another network than the welcome's", ACTOR),
    "bad_weights": ("weights that do not fit the network or hold non-finite values", ACTOR),
}
