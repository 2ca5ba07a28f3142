"""The gate (learner/gate.py): a test per refusal reason, the order the rules are asked in,
and what an admitted chunk carries (its stream, tail, sane counters). The arrays beyond the
base four are checked as the algorithms declare them (A3C's and DQN's records, and one of a
test's own)."""
from __future__ import annotations

import numpy as np
import pytest

from learner.actors import ActorTable
from learner.algos.a3c.algorithm import ARRAYS as A3C_ARRAYS
from learner.algos.dqn.algorithm import PRIORITIES
from learner.gate import BASE_ARRAYS, ArrayCheck, Gate, Rules
from protos import Message, ProtocolError, decode, encode
from protos.experience import ObsSpec, expected_frames

SPEC = ObsSpec(height=6, width=8, history=6, frames_per_step=6, n_actions=7)
RSPEC = ObsSpec(height=6, width=8, history=6, frames_per_step=6, n_actions=7, lstm_layers=1, lstm_size=4)
DQN = Rules(SPEC, BASE_ARRAYS, games=2, steps_per_message=8, action_repeat=6)
A3C = Rules(RSPEC, BASE_ARRAYS + ("behaviour_logp", "lstm_h", "lstm_c"), games=1, steps_per_message=5,
            action_repeat=6, checks=A3C_ARRAYS)
RECURRENT = {"behaviour_logp": np.full(3, -0.5, np.float32), "lstm_h": np.zeros((1, 4), np.float32),
             "lstm_c": np.ones((1, 4), np.float32)}


def chunk(n_steps=3, first=True, terminal=False, truncated=False, spec=SPEC, n_frames=None, frame_hw=None,
          actor="a", number=0, seq=0, episode_id=1, **arrays):
    if n_frames is None:
        n_frames = expected_frames(n_steps, first, terminal, spec)
    a = {"frames": np.zeros((n_frames, *(frame_hw or (spec.height, spec.width))), np.uint8),
         "actions": np.arange(n_steps, dtype=np.int32) % spec.n_actions,
         "rewards": np.zeros(n_steps, np.float32), "raw_rewards": np.zeros(n_steps, np.float32)}
    a.update(arrays)
    meta = {"actor_id": actor, "episode_id": episode_id, "seq": seq, "first": first, "terminal": terminal,
            "truncated": truncated, "n_steps": n_steps, "policy_version": 0, "chunk": number}
    return Message("experience", meta, a)


def table(*actors, keys=False, window=2):
    t = ActorTable(10.0, bind_keys=keys)
    for a in actors:
        t.hello(a, "host", 1, f"key-{a}" if keys else None, next_chunk=0, window=window)
    return t


def reason(msg, rules=DQN, actors=None, key=None, gate=None):
    v = (gate or Gate(rules, actors)).admit(msg, None, key)
    assert v.chunk is None and v.error is not None
    assert v.error.kind == "experience"
    return v.error.reason


def admitted(gate, msg, key=None, version=0):
    v = gate.admit(msg, None, key, version)
    assert v.error is None, v.error
    return v.chunk


# -- accepted ---------------------------------------------------------------------------------
@pytest.mark.parametrize("first", [False, True])
@pytest.mark.parametrize("end", ["none", "terminal", "truncated"])
@pytest.mark.parametrize("n_steps", [1, 8])
def test_well_formed_chunks_pass(first, end, n_steps):
    gate = Gate(DQN)
    if not first:  # a later chunk continues an open episode
        gate.applied(admitted(gate, chunk(8, first=True)), tail="t")
    c = admitted(gate, chunk(n_steps, first, end == "terminal", end == "truncated", seq=int(not first)))
    assert c.stream == ("a", 0) and c.tail == (None if first else "t") and c.step == (0 if first else 8)


def test_a_decoded_chunk_passes_and_a_recurrent_one_carries_its_arrays():
    msg = chunk(4)
    c = admitted(Gate(DQN), decode(encode("experience", msg.meta, msg.arrays)))
    assert c.n_steps == 4 and set(c.arrays) == set(BASE_ARRAYS)
    c = admitted(Gate(A3C), chunk(3, spec=RSPEC, **RECURRENT))
    assert c.arrays["lstm_c"].shape == (1, 4)


def test_boundary_actions_and_the_longest_chunk_pass():
    admitted(Gate(DQN), chunk(2, actions=np.array([0, SPEC.n_actions - 1], np.int32)))
    admitted(Gate(DQN), chunk(DQN.steps_per_message))


# -- refused: one test per reason, in the gate's order -------------------------------------------
def test_unregistered():
    assert reason(chunk(actor="ghost"), actors=table("a")) == "unregistered"


def test_wrong_peer():
    actors = table("a", keys=True)
    assert reason(chunk(), actors=actors, key="key-someone-else") == "wrong_peer"
    admitted(Gate(DQN, actors), chunk(), key="key-a")


def test_over_window():
    actors = table("a", window=2)
    assert reason(chunk(number=2), actors=actors) == "over_window"
    assert actors.get("a")["over_window"] == 1


def test_repeated_chunk():
    actors = table("a", window=4)
    gate = Gate(DQN, actors)
    admitted(gate, chunk(number=1))
    actors.grant("a", 1)  # the desk grants what it read
    for number in (0, 1):
        assert reason(chunk(number=number), gate=gate) == "repeated_chunk"
    admitted(gate, chunk(number=2))


def test_a_hello_forbids_numbers_below_its_next_chunk():
    actors = ActorTable(10.0)
    actors.hello("a", "host", 1, None, next_chunk=5, window=2)
    assert reason(chunk(number=4), actors=actors) == "repeated_chunk"
    admitted(Gate(DQN, actors), chunk(number=5))


def test_wrong_version_a_chunk_in_another_version_than_its_actors_hello():
    """A version-3 actor cannot leave flow control by sending version-2 chunks (no numbers)."""
    actors = table("a")
    assert reason(Message("experience", chunk().meta, chunk().arrays, version=2), actors=actors) == "wrong_version"
    actors.hello("b", "host", 1, None, next_chunk=None, window=2, protocol=2)
    admitted(Gate(DQN, actors), Message("experience", chunk(actor="b").meta, chunk().arrays, version=2))


def test_a_hello_in_another_version_re_registers_without_harm():
    actors = ActorTable(10.0)
    actors.hello("a", "host", 1, None, next_chunk=None, window=2, protocol=2)  # version 2: no numbers
    actors.hello("a", "host", 1, None, next_chunk=5, window=2, protocol=3)
    assert actors.upto("a") == 7 and actors.last_read("a") == 4 and actors.protocol("a") == 3


def test_bad_game():
    assert reason(_with(chunk(), game=DQN.games)) == "bad_game"
    admitted(Gate(DQN), _with(chunk(), game=DQN.games - 1))


def test_missing_array():
    assert reason(chunk(3, spec=RSPEC, **{k: v for k, v in RECURRENT.items() if k != "lstm_h"}), A3C) == "missing_array"


def test_unknown_array():
    """A DQN learner takes no recurrent arrays: they are not its algorithm's (not a bad shape)."""
    assert reason(chunk(3, **RECURRENT)) == "unknown_array"


@pytest.mark.parametrize("n_steps", [0, DQN.steps_per_message + 1])
def test_bad_field_n_steps_outside_one_to_steps_per_message(n_steps):
    assert reason(chunk(n_steps)) == "bad_field"


def test_bad_field_terminal_and_truncated_together():
    assert reason(chunk(3, terminal=True, truncated=True)) == "bad_field"


@pytest.mark.parametrize("hw", [(8, 6), (6, 9), (60, 80)])
def test_bad_shape_of_frames(hw):
    assert reason(chunk(3, frame_hw=hw)) == "bad_shape"


@pytest.mark.parametrize("delta", [-1, 1, 6])
def test_bad_shape_of_the_frame_count(delta):
    assert reason(chunk(3, n_frames=expected_frames(3, True, False, SPEC) + delta)) == "bad_shape"
    assert reason(chunk(3, first=False, terminal=True, n_frames=18)) == "bad_shape"  # a terminal step sends none


def test_bad_shape_of_the_lstm_state():
    assert reason(chunk(3, spec=RSPEC, **{**RECURRENT, "lstm_h": np.zeros((1, 5), np.float32)}), A3C) == "bad_shape"


@pytest.mark.parametrize("bad", [-1, 7, 2**31 - 1, -(2**31)])
def test_bad_value_of_an_action(bad):
    assert reason(chunk(3, actions=np.array([0, bad, 1], np.int32))) == "bad_value"


@pytest.mark.parametrize("name", ["rewards", "raw_rewards"])
@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_bad_value_of_a_reward(name, value):
    r = np.zeros(3, np.float32)
    r[1] = value
    assert reason(chunk(3, **{name: r})) == "bad_value"


def test_bad_value_of_behaviour_logp_and_lstm_state():
    for logp in ([-1.0, np.nan, 0.0], [-1.0, 0.5, 0.0]):
        assert reason(chunk(3, spec=RSPEC, **{**RECURRENT, "behaviour_logp": np.array(logp, np.float32)}),
                      A3C) == "bad_value"
    assert reason(chunk(3, spec=RSPEC, **{**RECURRENT, "lstm_c": np.full((1, 4), np.inf, np.float32)}),
                  A3C) == "bad_value"


def test_an_array_of_an_algorithm_s_own_is_checked_as_it_declares_and_finite_by_default():
    """The gate knows no array beyond the base four by name: a record's ArrayCheck says what its
    shape is (from the run's spec) and its bounds; a name declared without one: finite values."""
    own = Rules(RSPEC, BASE_ARRAYS + ("lstm_h", "behaviour_logp"), games=1, steps_per_message=5, action_repeat=6,
                checks={"lstm_h": ArrayCheck(shape=lambda spec: (spec.lstm_layers, 2 * spec.lstm_size), low=-1.0,
                                             high=1.0, means="in [-1, 1] (a state of a test's own)")})
    good = {"lstm_h": np.zeros((1, 8), np.float32), "behaviour_logp": np.full(3, 5.0, np.float32)}  # no bound declared
    assert admitted(Gate(own), chunk(3, spec=RSPEC, **good))
    assert reason(chunk(3, spec=RSPEC, **{**good, "lstm_h": np.zeros((1, 4), np.float32)}), own) == "bad_shape"
    with pytest.raises(ProtocolError, match=r"lstm_h must be in \[-1, 1\] \(a state of a test's own\)"):
        Gate(own).through(chunk(3, spec=RSPEC, **{**good, "lstm_h": np.full((1, 8), 2.0, np.float32)}),
                          lambda c: (None, None))
    nan = np.array([0.0, np.nan, 0.0], np.float32)
    assert reason(chunk(3, spec=RSPEC, **{**good, "behaviour_logp": nan}), own) == "bad_value"
    assert reason(chunk(3, spec=RSPEC, **{**RECURRENT, "lstm_h": np.zeros((1, 8), np.float32)}), A3C) == "bad_shape"


def test_bad_sequence():
    gate = Gate(DQN)
    assert reason(chunk(first=True, seq=1), gate=gate) == "bad_sequence"  # a first chunk has seq 0
    assert reason(chunk(first=False, seq=1), gate=gate) == "bad_sequence"  # no open episode
    gate.applied(admitted(gate, chunk(8, first=True)), tail="t")
    assert reason(chunk(first=False, seq=2), gate=gate) == "bad_sequence"  # a chunk skipped
    assert reason(chunk(first=False, seq=1, episode_id=9), gate=gate) == "bad_sequence"  # another episode
    assert admitted(gate, chunk(first=False, seq=1)).tail == "t"  # the open episode still waits for its chunk


def test_the_first_rule_broken_names_the_refusal():
    """A chunk that breaks every rule is refused for the earliest, as PROTOCOL.md orders them;
    mended one rule at a time, it is refused for the next."""
    actors = table("a", window=2)
    actors.hello("a", "host", 1, None, next_chunk=1, window=2)  # chunk 0 counts as read
    msg = _with(chunk(9, first=True, seq=3, terminal=True, truncated=True, frame_hw=(1, 1),
                      actions=np.full(9, 99, np.int32), rewards=np.full(9, np.nan, np.float32), **RECURRENT),
                actor_id="ghost", chunk=9, game=99)
    mends = [("unregistered", dict(actor_id="a")), ("over_window", dict(chunk=0)), ("repeated_chunk", dict(chunk=2)),
             ("bad_game", dict(game=0)), ("unknown_array", "arrays"), ("bad_field", dict(n_steps=4)),
             ("bad_field", dict(truncated=False)), ("bad_shape", "frames"), ("bad_value", "values"),
             ("bad_sequence", dict(seq=0))]
    for want, mend in mends:
        assert reason(msg, actors=actors) == want, want
        a = msg.arrays
        if mend == "arrays":
            a = {k: v for k, v in a.items() if k in BASE_ARRAYS}
        elif mend == "frames":
            a = {**a, "frames": np.zeros((expected_frames(4, True, True, SPEC), 6, 8), np.uint8)}
        elif mend == "values":
            a = {**a, "actions": np.zeros(4, np.int32), "rewards": np.zeros(4, np.float32),
                 "raw_rewards": np.zeros(4, np.float32)}
        msg = Message("experience", {**msg.meta, **(mend if isinstance(mend, dict) else {})}, a)
    admitted(Gate(DQN, actors), msg)


def test_a_codec_refusal_passes_through_naming_its_sender():
    actors = table("a", window=2)
    msg = chunk(number=1)
    frames = encode("experience", msg.meta, msg.arrays)
    frames[1] = b"\x00" * 3  # the frames array no longer decompresses
    with pytest.raises(ProtocolError) as info:
        decode(frames)
    v = Gate(DQN, actors).admit(None, info.value)
    assert v.error.reason == "bad_payload" and v.actor_id == "a" and v.named and v.inside
    assert v.answer == {"chunk": 1, "episode_id": 1, "seq": 0}


# -- counters ---------------------------------------------------------------------------------
def test_frames_played_is_what_the_actor_says_within_what_its_chunk_allows():
    gate, n = Gate(DQN), 3
    sent = expected_frames(n, True, False, SPEC)
    first = chunk(n)
    assert admitted(gate, _with(first, frames_played=5 + 6 * n)).frames_played == 5 + 6 * n  # a random first stack
    assert admitted(gate, _with(first, frames_played=6 * n)).frames_played == 6 * n  # padded: no tic played
    assert admitted(gate, _with(first, frames_played=6 * n + 7)).frames_played == sent  # more than it can have
    assert admitted(gate, _with(first, frames_played=6 * n - 1)).frames_played == sent  # fewer than it sent
    assert admitted(gate, first).frames_played == sent


def test_policy_lag_is_never_negative():
    gate = Gate(DQN)
    assert admitted(gate, _with(chunk(), policy_version=3), version=10).lag == 7
    # weights newer than the learner's (it restarted from an older checkpoint): lag 0, not refused
    assert admitted(gate, _with(chunk(), policy_version=10**12), version=10).lag == 0


def test_applied_closes_episodes_and_returns_their_summary():
    gate = Gate(DQN)
    c = admitted(gate, _with(chunk(2, terminal=True), episode={"score": 1, "kills": 2.0, "raw_score": float("nan"),
                                                               "colour": "red"}))
    assert gate.applied(c, tail=None) == {"score": 1.0, "kills": 2.0}
    assert gate.open == {}
    c = admitted(gate, chunk(8))
    assert gate.applied(c, tail="t") is None and gate.open[("a", 0)] == (1, 1, "t", 8)


def test_streams_are_per_game_and_bounded():
    gate = Gate(DQN, max_open=2)
    for game, actor in ((0, "a"), (1, "a"), (0, "b")):
        gate.applied(admitted(gate, _with(chunk(8, actor=actor), game=game)), tail=game)
    assert list(gate.open) == [("a", 1), ("b", 0)]  # the longest idle went first


def _with(msg: Message, **meta) -> Message:
    return Message("experience", {**msg.meta, **meta}, msg.arrays)


# -- Ape-X's actor priorities (--dqn.actor_priorities) ---------------------------------------
APEX = Rules(SPEC, BASE_ARRAYS + ("priorities",), games=2, steps_per_message=8, action_repeat=6,
             checks={"priorities": PRIORITIES})


def test_priorities_pass_when_declared_and_are_refused_otherwise():
    good = np.array([0.0, 0.5, 3.0], np.float32)
    assert admitted(Gate(APEX), decode(encode("experience", chunk(3).meta, {**chunk(3).arrays, "priorities": good})))
    assert reason(chunk(3), APEX) == "missing_array"  # declared, not sent
    assert reason(chunk(3, priorities=good)) == "unknown_array"  # sent, not declared


@pytest.mark.parametrize("bad", [[1.0, np.nan, 0.0], [1.0, np.inf, 0.0], [1.0, -0.5, 0.0]], ids=["nan", "inf", "negative"])
def test_bad_value_of_a_priority(bad):
    assert reason(chunk(3, priorities=np.array(bad, np.float32)), APEX) == "bad_value"


def test_priorities_of_the_wrong_length_are_refused_by_the_codec_and_the_refusal_counted():
    """One value a step: the codec checks the symbolic shape [n_steps] as it decodes, and the
    gate counts its refusal under the sender's name."""
    for n in (2, 4):
        with pytest.raises(ProtocolError) as e:
            decode(encode("experience", chunk(3).meta, {**chunk(3).arrays, "priorities": np.zeros(n, np.float32)}))
        assert e.value.reason == "bad_shape"
        gate = Gate(APEX)
        v = gate.admit(None, e.value)
        assert v.chunk is None and v.error.reason == "bad_shape"
