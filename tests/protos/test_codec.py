"""The wire codec: every kind round-trips, and every malformed message is refused with a
ProtocolError carrying a stable `reason`, before anything large is allocated."""
from __future__ import annotations

import lz4.block
import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import protos.codec as codec
from protos import KINDS, PROTOCOL_VERSION, Limits, Message, ProtocolError, decode, encode
from protos.messages import PROTOCOL_NAME

# --------------------------------------------------------------------------------------------
# Valid sample messages, one per kind
# --------------------------------------------------------------------------------------------

N_STEPS = 4
H, W = 6, 8


def _experience_arrays(n_steps=N_STEPS, n_frames=6 + 6 * N_STEPS, recurrent=False):
    rng = np.random.default_rng(0)
    arrays = {
        # Low-entropy frames so lz4 actually compresses them.
        "frames": (rng.integers(0, 4, size=(n_frames, H, W)) * 60).astype(np.uint8),
        "actions": rng.integers(0, 7, size=n_steps).astype(np.int32),
        "rewards": rng.standard_normal(n_steps).astype(np.float32),
        "raw_rewards": rng.standard_normal(n_steps).astype(np.float32),
    }
    if recurrent:
        arrays["behaviour_logp"] = -rng.random(n_steps).astype(np.float32)
        arrays["lstm_h"] = rng.standard_normal((1, 16)).astype(np.float32)
        arrays["lstm_c"] = rng.standard_normal((1, 16)).astype(np.float32)
    return arrays


def _experience_meta(n_steps=N_STEPS, **over):
    meta = {
        "actor_id": "actor-0", "episode_id": 3, "seq": 0, "first": True, "terminal": False,
        "truncated": False, "n_steps": n_steps, "policy_version": 7, "chunk": 0,
    }
    meta.update(over)
    return meta


def _weights_arrays():
    rng = np.random.default_rng(1)
    return {
        "trunk.conv.0.weight": rng.standard_normal((16, 6, 8, 8)).astype(np.float32),
        "trunk.conv.0.bias": np.zeros(16, np.float32),
        "head.weight": rng.standard_normal((7, 256)).astype(np.float32),
    }


SAMPLES = {
    "hello": ({"actor_id": "a1", "host": "box", "pid": 1234, "role": "actor", "next_chunk": 0}, {}),
    "welcome": ({
        "actor_id": "a1", "run_id": "run-2024", "algo": "dqn",
        "settings": {"version": 1, "env": {"history": 6, "delta_frames": False}, "steps_per_message": 8,
                     "send_window": 2, "seed": 1, "game_timeout_s": 30.0},
        "net": {"arch": "mnih2013", "head": "q", "history": 6, "height": 60, "width": 80, "n_actions": 7},
        "ports": {"experience": 5556, "weights": 5557}, "version": 0,
    }, {}),
    "heartbeat": ({"actor_id": "a1", "frames": 10_000, "episodes": 2, "version": 5, "dropped": 0,
                   "restarts": 1}, {}),
    "status": ({"registered": True, "version": 5, "epsilon": 0.5, "global_frames": 123,
                "stop": False, "credit_upto": 4}, {}),
    "weights_request": ({"actor_id": "a1", "have_version": 4}, {}),
    "weights": ({"version": 9, "epsilon": 0.1, "global_frames": 10, "algo": "dqn",
                 "net": {"arch": "nature"}}, _weights_arrays()),
    "experience": (_experience_meta(episode={"reward": 3.0, "frames": 100}),
                   _experience_arrays(recurrent=True)),
    "error": ({"reason": "unregistered", "detail": "no hello from actor a1"}, {}),
    "credit": ({"upto": 3}, {}),
    "policy_info_request": ({"request_id": 1}, {}),
    "policy_info": ({"request_id": 1, "algo": "dqn", "version": 3, "net": {"arch": "mnih2013"},
                     "action_names": ["ATTACK", "TURN_LEFT"], "spec": {"history": 6}, "env": {"screen": "RES_160X120"},
                     "max_batch": 64}, {}),
    "act": ({"request_id": 2, "session": "s1", "reset": True, "epsilon": 0.05},
            {"obs": np.zeros((1, 6, 60, 80), np.uint8)}),
    "act_result": ({"request_id": 2, "version": 3, "algo": "a3c", "batch": 4},
                   {"actions": np.array([1], np.int32), "probs": np.full((1, 7), 1 / 7, np.float32),
                    "value": np.zeros(1, np.float32)}),
    "session_reset": ({"request_id": 3, "session": "s1"}, {}),
}


def _sample(kind):
    meta, arrays = SAMPLES[kind]
    return dict(meta), {k: v.copy() for k, v in arrays.items()}


def _repack(frames, mutate):
    """Decode frame 0, let `mutate` edit the header dict in place, re-encode it."""
    header = msgpack.unpackb(frames[0], raw=False)
    mutate(header)
    return [msgpack.packb(header, use_bin_type=True)] + list(frames[1:])


def _reason(frames, **kw):
    with pytest.raises(ProtocolError) as info:
        decode(frames, **kw)
    return info.value.reason


# --------------------------------------------------------------------------------------------
# Round trips
# --------------------------------------------------------------------------------------------

def test_samples_cover_every_kind():
    assert set(SAMPLES) == set(KINDS)


@pytest.mark.parametrize("compress", [True, False], ids=["lz4", "raw"])
@pytest.mark.parametrize("kind", sorted(KINDS))
def test_every_kind_round_trips(kind, compress):
    meta, arrays = _sample(kind)
    frames = encode(kind, meta, arrays, compress=compress)
    assert len(frames) == 1 + len(arrays)
    msg = decode(frames)
    assert isinstance(msg, Message)
    assert msg.kind == kind
    assert msg.meta == meta
    assert set(msg.arrays) == set(arrays)
    for name, arr in arrays.items():
        got = msg.arrays[name]
        assert got.dtype == arr.dtype
        assert got.shape == arr.shape
        np.testing.assert_array_equal(got, arr)


def test_compressible_payload_is_sent_as_lz4_and_raw_when_asked():
    meta, arrays = _sample("experience")
    header = msgpack.unpackb(encode("experience", meta, arrays, compress=True)[0])
    codecs = {d[0]: d[3] for d in header["arrays"]}
    assert codecs["frames"] == "lz4"
    header = msgpack.unpackb(encode("experience", meta, arrays, compress=False)[0])
    assert {d[3] for d in header["arrays"]} == {"raw"}


def test_incompressible_payload_falls_back_to_raw():
    meta, arrays = _sample("experience")
    arrays["frames"] = np.random.default_rng(5).integers(0, 256, arrays["frames"].shape, dtype=np.uint8)
    frames = encode("experience", meta, arrays, compress=True)
    header = msgpack.unpackb(frames[0])
    assert {d[0]: d[3] for d in header["arrays"]}["frames"] == "raw"
    np.testing.assert_array_equal(decode(frames).arrays["frames"], arrays["frames"])


def test_zero_length_arrays_round_trip():
    # A terminal single-step chunk that is not first carries no frames at all.
    meta = _experience_meta(n_steps=1, first=False, terminal=True)
    arrays = _experience_arrays(n_steps=1, n_frames=0)
    for compress in (True, False):
        msg = decode(encode("experience", meta, arrays, compress=compress))
        assert msg.arrays["frames"].shape == (0, H, W)


def test_experience_without_optional_arrays_and_fields_round_trips():
    meta = _experience_meta()
    msg = decode(encode("experience", meta, _experience_arrays()))
    assert "lstm_h" not in msg.arrays and "episode" not in msg.meta


def test_heartbeat_optional_field_may_be_omitted():
    meta, _ = _sample("heartbeat")
    del meta["restarts"]
    assert decode(encode("heartbeat", meta)).meta == meta


def test_weights_accept_any_names_and_shapes_of_float32():
    arrays = {"a": np.ones((2, 3, 4, 5), np.float32), "b.c-d_e": np.ones(0, np.float32)}
    meta, _ = _sample("weights")
    msg = decode(encode("weights", meta, arrays))
    assert {k: v.shape for k, v in msg.arrays.items()} == {"a": (2, 3, 4, 5), "b.c-d_e": (0,)}


def test_zero_dim_array_keeps_its_shape():
    meta, _ = _sample("weights")
    msg = decode(encode("weights", meta, {"scalar": np.array(3.0, dtype=np.float32)}))
    assert msg.arrays["scalar"].shape == ()


def test_non_contiguous_array_round_trips():
    meta, _ = _sample("weights")
    a = np.arange(24, dtype=np.float32).reshape(4, 6)[:, ::2].T
    assert not a.flags.c_contiguous
    np.testing.assert_array_equal(decode(encode("weights", meta, {"a": a})).arrays["a"], a)


def test_decode_accepts_memoryview_and_bytearray_frames():
    meta, arrays = _sample("experience")
    frames = encode("experience", meta, arrays)
    mixed = [bytearray(frames[0])] + [memoryview(f) for f in frames[1:]]
    np.testing.assert_array_equal(decode(mixed).arrays["actions"], arrays["actions"])


def test_expect_accepts_listed_kinds():
    frames = encode("error", {"reason": "x", "detail": "d"})
    assert decode(frames, expect="error").kind == "error"
    assert decode(frames, expect=("hello", "error")).kind == "error"


# --------------------------------------------------------------------------------------------
# Header-level rejection
# --------------------------------------------------------------------------------------------

def test_no_frames_is_rejected():
    assert _reason([]) == "empty"
    assert _reason(None) == "empty"


def test_random_bytes_header_is_rejected():
    # 0xc1 is the one byte msgpack never uses.
    assert _reason([b"\xc1\x00\xff garbage"]) == "bad_header"


def test_non_msgpack_header_is_rejected():
    assert _reason([b'{"p": "doomfleet", "v": 1}']) == "bad_header"
    # Valid msgpack followed by trailing bytes is not one header.
    assert _reason([msgpack.packb({"p": PROTOCOL_NAME}) + b"\x00"]) == "bad_header"


def test_header_that_is_not_a_map_is_rejected():
    assert _reason([msgpack.packb([1, 2, 3])]) == "bad_header"
    assert _reason([msgpack.packb("doomfleet")]) == "bad_header"


def test_header_of_another_protocol_is_rejected():
    frames = _repack(encode("error", {"reason": "x", "detail": "d"}), lambda h: h.update(p="other"))
    assert _reason(frames) == "bad_header"
    frames = _repack(encode("error", {"reason": "x", "detail": "d"}), lambda h: h.pop("p"))
    assert _reason(frames) == "bad_header"


@pytest.mark.parametrize("version", [PROTOCOL_VERSION + 1, 0, -1, "1", None])
def test_wrong_protocol_version_is_rejected(version):
    frames = _repack(encode("error", {"reason": "x", "detail": "d"}), lambda h: h.update(v=version))
    assert _reason(frames) == "wrong_version"


@pytest.mark.parametrize("version", [True, float(PROTOCOL_VERSION)])
def test_version_of_another_type_equal_to_current_is_rejected(version):
    frames = _repack(encode("error", {"reason": "x", "detail": "d"}), lambda h: h.update(v=version))
    assert _reason(frames) == "wrong_version"


@pytest.mark.parametrize("kind", ["bogus", "", 3, None, ["hello"]])
def test_unknown_kind_is_rejected(kind):
    frames = _repack(encode("error", {"reason": "x", "detail": "d"}), lambda h: h.update(kind=kind))
    assert _reason(frames) == "unknown_kind"


def test_unexpected_kind_is_rejected_via_expect():
    frames = encode("error", {"reason": "x", "detail": "d"})
    assert _reason(frames, expect="hello") == "unexpected_kind"
    assert _reason(frames, expect=("hello", "heartbeat")) == "unexpected_kind"


def test_oversized_header_is_rejected():
    frames = encode("error", {"reason": "x" * 2000, "detail": "d"})
    assert _reason(frames, limits=Limits(max_header_bytes=1000)) == "oversized"


def test_overlong_containers_in_header_are_rejected():
    meta, _ = _sample("welcome")
    meta["settings"] = {f"k{i}": i for i in range(50)}
    assert _reason(encode("welcome", meta), limits=Limits(max_container_len=10)) == "bad_field"


# --------------------------------------------------------------------------------------------
# msgpack extension types
# --------------------------------------------------------------------------------------------

def test_ext_type_in_meta_is_rejected():
    meta, _ = _sample("welcome")
    meta["settings"] = {"x": msgpack.ExtType(42, b"payload")}
    assert _reason(encode("welcome", meta)) == "bad_field"


def test_ext_type_as_header_value_is_rejected():
    frames = _repack(encode("error", {"reason": "x", "detail": "d"}), lambda h: h.update(kind=msgpack.ExtType(1, b"")))
    assert _reason(frames) == "unknown_kind"  # a kind that is not a string is no kind


def test_ext_type_as_whole_header_is_rejected():
    assert _reason([msgpack.packb(msgpack.ExtType(7, b"\x00" * 8))]) == "bad_header"


def test_timestamp_ext_type_in_meta_is_rejected():
    meta, _ = _sample("welcome")
    meta["settings"] = {"when": msgpack.Timestamp(1, 0)}
    assert _reason(encode("welcome", meta)) == "bad_field"


# --------------------------------------------------------------------------------------------
# Meta fields
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("kind", sorted(KINDS))
def test_missing_required_field_is_rejected(kind):
    meta, arrays = _sample(kind)
    required = [n for n, (_, req) in KINDS[kind].meta.items() if req]
    for name in required:
        m = dict(meta)
        del m[name]
        frames = encode(kind, m, arrays)
        assert _reason(frames) == "missing_field", name


def test_unknown_field_is_rejected():
    meta, _ = _sample("hello")
    meta["surprise"] = 1
    assert _reason(encode("hello", meta)) == "unknown_field"


def test_an_unknown_field_is_unknown_whatever_it_holds():
    """PROTOCOL.md: a field the kind does not have is `unknown_field`, its value never looked at
    (an extension type in it included); in a known field the same value is a `bad_field`."""
    ext = msgpack.ExtType(5, b"\x00" * 8)
    frames = _repack(encode("hello", _sample("hello")[0]), lambda h: h["meta"].update(surprise={"deep": [ext]}))
    assert _reason(frames) == "unknown_field"
    frames = _repack(encode("hello", _sample("hello")[0]), lambda h: h["meta"].update(host=ext))
    assert _reason(frames) == "bad_field"


def test_meta_that_is_not_a_map_is_rejected():
    frames = _repack(encode("error", {"reason": "x", "detail": "d"}), lambda h: h.update(meta=["reason", "x"]))
    assert _reason(frames) == "bad_header"


@pytest.mark.parametrize("kind,field,value", [
    # bool where uint is expected, and a uint where bool is expected
    ("hello", "pid", True),
    ("hello", "pid", False),
    ("status", "registered", 1),
    ("status", "stop", 0),
    # uint range
    ("hello", "pid", -1),
    ("heartbeat", "frames", 1.0),
    ("heartbeat", "frames", "10"),
    ("heartbeat", "restarts", None),
    # float
    ("status", "epsilon", float("nan")),
    ("status", "epsilon", float("inf")),
    ("status", "epsilon", "0.5"),
    ("status", "epsilon", True),
    # str
    ("hello", "actor_id", 5),
    ("hello", "actor_id", b"bytes-not-str"),
    ("error", "reason", None),
    # map
    ("welcome", "settings", [1, 2]),
    ("welcome", "settings", "x"),
    ("welcome", "net", {b"bytes-key": 1}),
])
def test_mistyped_field_is_rejected(kind, field, value):
    meta, arrays = _sample(kind)
    meta[field] = value
    assert _reason(encode(kind, meta, arrays)) == "bad_field"


def test_int_is_accepted_where_float_is_expected():
    meta, _ = _sample("status")
    meta["epsilon"] = 1
    assert decode(encode("status", meta)).meta["epsilon"] == 1


def test_largest_uint_is_accepted():
    meta, _ = _sample("hello")
    meta["pid"] = 2**64 - 1  # msgpack's uint64: a random 64-bit episode id fits
    assert decode(encode("hello", meta)).meta["pid"] == 2**64 - 1


def test_overlong_str_field_is_rejected():
    meta, _ = _sample("hello")
    meta["host"] = "x" * 101
    assert _reason(encode("hello", meta), limits=Limits(max_str_len=100)) == "bad_field"


@pytest.mark.parametrize("actor_id", ["", "x" * 256, "é" * 128])
def test_an_actor_id_is_a_zeromq_identity_of_1_to_255_bytes(actor_id):
    meta, _ = _sample("hello")
    meta["actor_id"] = actor_id
    assert _reason(encode("hello", meta)) == "bad_field"
    meta["actor_id"] = "x" * 255
    assert decode(encode("hello", meta)).meta["actor_id"] == meta["actor_id"]


def test_nested_strings_and_containers_keep_the_limits_and_the_sender_stays_named():
    """A string, key or container over the limit inside a map is a bad field, not a bad
    header: the error can still name the actor id and the chunk."""
    meta, arrays = _sample("experience")
    for episode in ({"note": "x" * 5000}, {"x" * 5000: 1}, {"k": list(range(5000))},
                    {f"k{i}": i for i in range(5000)}, {"k": msgpack.ExtType(1, b"")}, {1: 2}):
        with pytest.raises(ProtocolError) as info:
            decode(encode("experience", {**meta, "episode": episode}, arrays))
        assert info.value.reason == "bad_field", episode
        assert info.value.field("actor_id", "id") == meta["actor_id"] and info.value.field("chunk", "uint") is not None


def test_map_with_int_keys_is_rejected():
    meta, _ = _sample("welcome")
    meta["ports"] = {1: 5556}
    assert _reason(encode("welcome", meta)) == "bad_field"


# --------------------------------------------------------------------------------------------
# Frame list and array descriptors
# --------------------------------------------------------------------------------------------

def test_fewer_payload_frames_than_declared_is_rejected():
    meta, arrays = _sample("experience")
    frames = encode("experience", meta, arrays)
    assert _reason(frames[:-1]) == "frame_count"
    assert _reason(frames[:1]) == "frame_count"


def test_more_payload_frames_than_declared_is_rejected():
    meta, arrays = _sample("experience")
    frames = encode("experience", meta, arrays)
    assert _reason(frames + [b"extra"]) == "frame_count"
    assert _reason(encode("hello", _sample("hello")[0]) + [b""]) == "frame_count"


@pytest.mark.parametrize("compress", [True, False], ids=["lz4", "raw"])
def test_truncated_payload_bytes_are_rejected(compress):
    meta, arrays = _sample("experience")
    frames = encode("experience", meta, arrays, compress=compress)
    frames[1] = frames[1][:-1]  # frames array
    assert _reason(frames) == "bad_payload"
    frames = encode("experience", meta, arrays, compress=compress)
    frames[1] = frames[1][: len(frames[1]) // 2]
    assert _reason(frames) == "bad_payload"


def test_raw_payload_longer_than_shape_is_rejected():
    meta, arrays = _sample("experience")
    frames = encode("experience", meta, arrays, compress=False)
    frames[2] = frames[2] + b"\x00\x00\x00\x00"  # actions
    assert _reason(frames) == "bad_payload"


def test_corrupt_lz4_block_is_rejected():
    meta, arrays = _sample("experience")
    frames = encode("experience", meta, arrays, compress=True)
    header = msgpack.unpackb(frames[0])
    assert header["arrays"][0][3] == "lz4"
    frames[1] = b"\xff" * len(frames[1])
    assert _reason(frames) == "bad_payload"


def _set_desc(frames, name, index, value):
    def mutate(h):
        for d in h["arrays"]:
            if d[0] == name:
                d[index] = value
    return _repack(frames, mutate)


def test_wrong_dtype_for_schema_is_rejected():
    meta, arrays = _sample("experience")
    arrays["actions"] = arrays["actions"].astype(np.int64)
    assert _reason(encode("experience", meta, arrays)) == "bad_dtype"
    meta, arrays = _sample("experience")
    arrays["rewards"] = arrays["rewards"].astype(np.float64)  # float64 is not a wire dtype
    assert _reason(encode("experience", meta, arrays)) == "bad_dtype"


def test_dtype_outside_wire_dtypes_is_rejected():
    meta, arrays = _sample("experience")
    frames = encode("experience", meta, arrays, compress=False)
    for bad in ("float16", "object", "<U4", "V8", None, 3):
        assert _reason(_set_desc(frames, "actions", 1, bad)) == "bad_dtype"


def test_free_arrays_of_wrong_dtype_are_rejected():
    meta, _ = _sample("weights")
    assert _reason(encode("weights", meta, {"w": np.ones(3, np.uint8)})) == "bad_dtype"
    assert _reason(encode("weights", meta, {"w": np.ones(3, np.int32)})) == "bad_dtype"


def test_bool_array_travels_as_uint8_which_weights_refuse():
    meta, _ = _sample("weights")
    # bool travels as uint8, which weights (float32 only) refuse.
    assert _reason(encode("weights", meta, {"mask": np.ones(3, bool)})) == "bad_dtype"


def test_actions_length_other_than_n_steps_is_rejected():
    meta, arrays = _sample("experience")
    arrays["actions"] = arrays["actions"][:-1]
    assert _reason(encode("experience", meta, arrays)) == "bad_shape"


def test_rewards_length_other_than_n_steps_is_rejected():
    for name in ("rewards", "raw_rewards", "behaviour_logp"):
        meta, arrays = _sample("experience")
        arrays[name] = np.concatenate([arrays[name], arrays[name][:1]])
        assert _reason(encode("experience", meta, arrays)) == "bad_shape", name


def test_n_steps_that_disagrees_with_arrays_is_rejected():
    meta, arrays = _sample("experience")
    meta["n_steps"] = N_STEPS + 1
    assert _reason(encode("experience", meta, arrays)) == "bad_shape"


def test_wrong_number_of_dims_is_rejected():
    meta, arrays = _sample("experience")
    arrays["actions"] = arrays["actions"].reshape(N_STEPS, 1)
    assert _reason(encode("experience", meta, arrays)) == "bad_shape"
    meta, arrays = _sample("experience")
    arrays["frames"] = arrays["frames"].reshape(-1)
    assert _reason(encode("experience", meta, arrays)) == "bad_shape"


def test_shared_symbols_must_agree_across_arrays():
    meta, arrays = _sample("experience")
    arrays["lstm_c"] = np.zeros((1, 8), np.float32)  # lstm_h is (1, 16)
    assert _reason(encode("experience", meta, arrays)) == "bad_shape"
    meta, arrays = _sample("experience")
    arrays["lstm_c"] = np.zeros((2, 16), np.float32)
    assert _reason(encode("experience", meta, arrays)) == "bad_shape"


def test_missing_required_array_is_rejected():
    meta, arrays = _sample("experience")
    del arrays["raw_rewards"]
    assert _reason(encode("experience", meta, arrays)) == "missing_array"


def test_unknown_array_is_rejected():
    meta, arrays = _sample("experience")
    arrays["extra"] = np.zeros(2, np.float32)
    assert _reason(encode("experience", meta, arrays)) == "unknown_array"
    assert _reason(encode("hello", _sample("hello")[0], {"x": np.zeros(1, np.uint8)})) == "unknown_array"


def test_duplicate_array_name_is_rejected():
    meta, _ = _sample("weights")
    frames = encode("weights", meta, {"a": np.ones(2, np.float32), "b": np.ones(2, np.float32)})
    assert _reason(_set_desc(frames, "b", 0, "a")) == "bad_array"


@pytest.mark.parametrize("name", ["", "a/b", "x" * 129, "with space", 5, None, "é"])
def test_bad_array_name_is_rejected(name):
    meta, _ = _sample("weights")
    frames = encode("weights", meta, {"a": np.ones(2, np.float32)})
    assert _reason(_set_desc(frames, "a", 0, name)) == "bad_array"


@pytest.mark.parametrize("desc", [
    "not-a-list", ["a", "float32", [2]], ["a", "float32", [2], "raw", "extra"], None, {"a": 1},
])
def test_malformed_descriptor_is_rejected(desc):
    meta, _ = _sample("weights")
    frames = encode("weights", meta, {"a": np.ones(2, np.float32)})
    frames = _repack(frames, lambda h: h.update(arrays=[desc]))
    assert _reason(frames) == "bad_array"


def test_arrays_field_that_is_not_a_list_is_rejected():
    frames = _repack(encode("error", {"reason": "x", "detail": "d"}), lambda h: h.update(arrays={"a": 1}))
    assert _reason(frames) == "bad_array"


def test_too_many_arrays_are_rejected():
    meta, _ = _sample("weights")
    arrays = {f"w{i}": np.ones(1, np.float32) for i in range(5)}
    assert _reason(encode("weights", meta, arrays), limits=Limits(max_arrays=4)) == "bad_array"


@pytest.mark.parametrize("shape", [[-1], [2.0], [True], "2", [[2]], None, [2**63]])
def test_malformed_shape_is_rejected(shape):
    meta, _ = _sample("weights")
    frames = encode("weights", meta, {"a": np.ones(2, np.float32)}, compress=False)
    assert _reason(_set_desc(frames, "a", 2, shape)) == "bad_shape"


def test_too_many_dims_are_rejected():
    meta, _ = _sample("weights")
    frames = encode("weights", meta, {"a": np.ones((1, 1, 1, 1, 2), np.float32)})
    assert _reason(frames) == "bad_shape"  # default max_ndim is 4
    frames = encode("weights", meta, {"a": np.ones((1, 2), np.float32)})
    assert _reason(frames, limits=Limits(max_ndim=1)) == "bad_shape"


@pytest.mark.parametrize("codec_name", ["zstd", "", None, 1, "LZ4"])
def test_unknown_codec_is_rejected(codec_name):
    meta, _ = _sample("weights")
    frames = encode("weights", meta, {"a": np.ones(2, np.float32)})
    assert _reason(_set_desc(frames, "a", 3, codec_name)) == "bad_codec"


def test_lz4_on_empty_array_is_rejected():
    meta, _ = _sample("weights")
    frames = encode("weights", meta, {"a": np.ones(0, np.float32)}, compress=False)
    assert _reason(_set_desc(frames, "a", 3, "lz4")) == "bad_codec"


# --------------------------------------------------------------------------------------------
# Oversized declarations and lz4 bombs: refused before allocation
# --------------------------------------------------------------------------------------------

@pytest.fixture
def no_decompress(monkeypatch):
    """Fail loudly (not with ProtocolError) if the decoder gets as far as decompressing."""
    def boom(*a, **k):
        raise AssertionError("decompress called for a message that should be refused earlier")
    monkeypatch.setattr(codec.lz4.block, "decompress", boom)


def _giant_weights(shape, codec_name="lz4", payload=b"\x00"):
    meta, _ = _sample("weights")
    frames = encode("weights", meta, {"a": np.ones(1, np.float32)}, compress=False)
    frames = _set_desc(frames, "a", 2, list(shape))
    frames = _set_desc(frames, "a", 3, codec_name)
    frames[1] = payload
    return frames


@pytest.mark.parametrize("shape", [[2**40], [2**31, 2**31], [2**62, 2**62, 2**62, 2**62]])
def test_giant_declared_shape_is_refused_before_allocation(shape, no_decompress):
    tiny = lz4.block.compress(b"\x00" * 64, store_size=False)
    assert _reason(_giant_weights(shape, payload=tiny)) == "oversized"
    assert _reason(_giant_weights(shape, "raw", b"")) == "oversized"


def test_array_over_small_limit_is_refused(no_decompress):
    limits = Limits(max_array_bytes=1000, max_message_bytes=10_000)
    tiny = lz4.block.compress(b"\x00" * 64, store_size=False)
    assert _reason(_giant_weights([251], payload=tiny), limits=limits) == "oversized"  # 1004 bytes
    assert _reason(_giant_weights([10, 10, 10, 10], payload=tiny), limits=limits) == "oversized"


def test_array_at_small_limit_is_accepted():
    limits = Limits(max_array_bytes=1000, max_message_bytes=10_000)
    meta, _ = _sample("weights")
    msg = decode(encode("weights", meta, {"a": np.zeros(250, np.float32)}), limits=limits)
    assert msg.arrays["a"].shape == (250,)


def test_message_total_over_limit_is_refused(no_decompress):
    limits = Limits(max_array_bytes=1000, max_message_bytes=1500)
    meta, _ = _sample("weights")
    arrays = {"a": np.zeros(200, np.float32), "b": np.zeros(200, np.float32)}  # 800 + 800 bytes
    assert _reason(encode("weights", meta, arrays), limits=limits) == "oversized"


def test_experience_frames_over_limit_are_refused(no_decompress):
    meta, arrays = _sample("experience")
    limits = Limits(max_array_bytes=arrays["frames"].nbytes - 1)
    assert _reason(encode("experience", meta, arrays), limits=limits) == "oversized"


def test_lz4_bomb_decompressing_past_declared_shape_is_rejected():
    # 10 MB of zeros compress to ~40 kB; the message declares a 100-byte array.
    bomb = lz4.block.compress(b"\x00" * 10_000_000, store_size=False)
    assert len(bomb) < 100_000
    meta, _ = _sample("weights")
    frames = encode("weights", meta, {"a": np.zeros(25, np.float32)}, compress=False)
    frames = _set_desc(frames, "a", 3, "lz4")
    frames[1] = bomb
    assert _reason(frames) == "bad_payload"


def test_lz4_block_with_stored_size_claiming_gigabytes_is_rejected():
    # A size-prefixed block whose prefix claims 4 GiB; the decoder must not trust it.
    block = b"\xff\xff\xff\xff" + lz4.block.compress(b"\x00" * 100, store_size=False)
    meta, _ = _sample("weights")
    frames = encode("weights", meta, {"a": np.zeros(25, np.float32)}, compress=False)
    frames = _set_desc(frames, "a", 3, "lz4")
    frames[1] = block
    assert _reason(frames) == "bad_payload"


def test_tiny_lz4_payload_for_large_declared_shape_is_rejected():
    # Within limits, but the block decompresses to far fewer bytes than the shape needs.
    tiny = lz4.block.compress(b"\x00" * 100, store_size=False)
    limits = Limits(max_array_bytes=1 << 20, max_message_bytes=1 << 20)
    assert _reason(_giant_weights([1 << 18], payload=tiny), limits=limits) == "bad_payload"


def test_lz4_payload_shorter_than_declared_shape_is_rejected():
    # Compressed data of a 20-element array declared as 25 elements.
    block = lz4.block.compress(np.zeros(20, np.float32).tobytes(), store_size=False)
    assert _reason(_giant_weights([25], payload=block)) == "bad_payload"


# --------------------------------------------------------------------------------------------
# Fuzzing: nothing but ProtocolError ever escapes
# --------------------------------------------------------------------------------------------

FUZZ_LIMITS = Limits(max_header_bytes=8192, max_array_bytes=1 << 16, max_message_bytes=1 << 17,
                     max_container_len=256, max_str_len=256)


def _decode_or_protocol_error(frames):
    try:
        msg = decode(frames, limits=FUZZ_LIMITS)
    except ProtocolError as e:
        assert isinstance(e.reason, str) and e.reason
        return None
    assert isinstance(msg, Message) and msg.kind in KINDS
    return msg


_BASES = [
    encode("experience", *_sample("experience"), compress=True),
    encode("experience", *_sample("experience"), compress=False),
    encode("weights", SAMPLES["weights"][0], {"a": np.zeros((4, 4), np.float32),
                                              "b": np.arange(6, dtype=np.float32)}),
    encode("status", SAMPLES["status"][0]),
    encode("welcome", SAMPLES["welcome"][0]),
]

_FUZZ = settings(max_examples=250, deadline=None, database=None,
                 suppress_health_check=[HealthCheck.too_slow])

msgpack_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats()
    | st.text(max_size=20) | st.binary(max_size=20)
    | st.builds(msgpack.ExtType, st.integers(0, 127), st.binary(max_size=8)),
    lambda children: st.lists(children, max_size=5)
    | st.dictionaries(st.text(max_size=8), children, max_size=5),
    max_leaves=8,
)


@_FUZZ
@given(st.lists(st.binary(max_size=300), min_size=1, max_size=5))
def test_random_byte_frames_raise_only_protocol_error(frames):
    _decode_or_protocol_error(frames)


@_FUZZ
@given(st.sampled_from(range(len(_BASES))), st.data())
def test_random_byte_mutations_raise_only_protocol_error(base, data):
    frames = list(_BASES[base])
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(frames) - 1))
        f = bytearray(frames[i])
        op = data.draw(st.sampled_from(["flip", "truncate", "insert", "drop_frame", "dup_frame"]))
        if op == "flip" and f:
            j = data.draw(st.integers(0, len(f) - 1))
            f[j] = data.draw(st.integers(0, 255))
        elif op == "truncate":
            f = f[: data.draw(st.integers(0, len(f)))]
        elif op == "insert":
            j = data.draw(st.integers(0, len(f)))
            f[j:j] = data.draw(st.binary(min_size=1, max_size=8))
        elif op == "drop_frame" and len(frames) > 1:
            del frames[i]
            continue
        elif op == "dup_frame":
            frames.insert(i, bytes(f))
        frames[i] = bytes(f)
    _decode_or_protocol_error(frames)


def _paths(obj, prefix=()):
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for k, v in enumerate(obj):
            yield from _paths(v, prefix + (k,))


@_FUZZ
@given(st.sampled_from(range(len(_BASES))), st.data())
def test_random_header_value_mutations_raise_only_protocol_error(base, data):
    frames = list(_BASES[base])
    header = msgpack.unpackb(frames[0], raw=False)
    paths = [p for p in _paths(header) if p]
    for _ in range(data.draw(st.integers(1, 3))):
        path = data.draw(st.sampled_from(paths))
        node = header
        try:
            for k in path[:-1]:
                node = node[k]
            if data.draw(st.booleans()) or not isinstance(node, dict):
                node[path[-1]] = data.draw(msgpack_values)
            else:
                del node[path[-1]]
        except (KeyError, IndexError, TypeError):
            continue  # an earlier mutation changed the structure above this path
    frames[0] = msgpack.packb(header, use_bin_type=True)
    _decode_or_protocol_error(frames)


plausible_descs = st.tuples(
    st.sampled_from(["frames", "actions", "rewards", "raw_rewards", "lstm_h", "w"]) | st.text(max_size=4),
    st.sampled_from(["uint8", "int32", "int64", "float32", "float64"]),
    st.lists(st.integers(0, 70) | st.integers(0, 2**63), max_size=5),
    st.sampled_from(["raw", "lz4"]),
).map(list)


@settings(_FUZZ, max_examples=150)
@given(
    kind=st.sampled_from(sorted(KINDS)) | st.text(max_size=10),
    meta=st.dictionaries(st.text(max_size=12), msgpack_values, max_size=6),
    descs=st.lists(plausible_descs | st.lists(msgpack_values, min_size=4, max_size=4), max_size=4),
    payloads=st.lists(st.binary(max_size=200), max_size=4),
)
def test_random_well_framed_headers_raise_only_protocol_error(kind, meta, descs, payloads):
    header = {"p": PROTOCOL_NAME, "v": PROTOCOL_VERSION, "kind": kind, "meta": meta, "arrays": descs}
    _decode_or_protocol_error([msgpack.packb(header, use_bin_type=True)] + payloads)
