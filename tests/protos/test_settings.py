"""The actor settings of a welcome: exactly what an actor needs, read by the fields it knows, so
a newer learner's additions do not stop older actors; and the welcome itself is an open kind."""
import msgpack
import pytest

from protos import ProtocolError, decode, encode
from protos.settings import SETTINGS_VERSION, ActorSettings, read_settings

GOOD = ActorSettings(env={"scenario": "basic", "history": 6}, steps_per_message=8, send_window=2, seed=1,
                     game_timeout_s=30.0)


def welcome(**extra):
    return {"actor_id": "a1", "run_id": "r", "algo": "dqn", "settings": GOOD.to_wire(),
            "net": {"arch": "mnih2013", "head": "q"}, "ports": {"experience": 1, "weights": 2}, "version": 0, **extra}


def test_settings_round_trip_through_a_welcome():
    msg = decode(encode("welcome", welcome()), expect="welcome")
    got, ignored = read_settings(msg.meta["settings"])
    assert got == GOOD and ignored == []


def test_fields_a_reader_does_not_know_are_ignored_and_named():
    wire = dict(GOOD.to_wire(), frame_budget=7, env=dict(GOOD.env, crop="none"))
    got, ignored = read_settings(wire)
    assert got.steps_per_message == 8 and ignored == ["frame_budget"]
    assert got.env["crop"] == "none"  # env is passed on whole: the actor keeps the EnvConfig fields it knows


def test_a_welcome_with_a_new_field_still_decodes_without_it():
    msg = decode(encode("welcome", welcome(compression="zstd")), expect="welcome")
    assert "compression" not in msg.meta and msg.meta["run_id"] == "r"


def test_an_open_kind_still_refuses_what_no_kind_may_hold():
    with pytest.raises(ProtocolError, match="bad_field"):
        decode(encode("welcome", welcome(when=msgpack.Timestamp(1, 0))), expect="welcome")


def test_closed_kinds_keep_rejecting_unknown_fields():
    with pytest.raises(ProtocolError, match="unknown_field"):
        decode(encode("hello", {"actor_id": "a", "host": "h", "pid": 1, "role": "actor", "next_chunk": 0, "x": 1}))


@pytest.mark.parametrize("change", [
    {"version": SETTINGS_VERSION + 1}, {"version": None}, {"env": "basic"}, {"send_window": 0},
    {"steps_per_message": 2.5}, {"seed": True}, {"game_timeout_s": "30"}, {"games": 0}, {"games": 65},
    {"games": 2.0}, {"actor_seed": -1}, {"actor_seed": 2**62 + 1}, {"actor_seed": 3.0}, {"actor_seed": False},
])
def test_settings_an_actor_cannot_act_on_are_refused_with_the_reason(change):
    wire = dict(GOOD.to_wire(), **change)
    with pytest.raises(ProtocolError, match="bad_settings"):
        read_settings(wire)
    missing = GOOD.to_wire()
    missing.pop("send_window")
    with pytest.raises(ProtocolError, match="settings.send_window"):
        read_settings(missing)


def test_games_is_optional_and_one_when_a_learner_does_not_send_it():
    wire = GOOD.to_wire()
    assert wire["games"] == 1
    wire.pop("games")  # an older learner
    got, ignored = read_settings(wire)
    assert got.games == 1 and ignored == []
    got, _ = read_settings(dict(GOOD.to_wire(), games=4))
    assert got.games == 4


def test_an_actor_plays_with_the_seed_its_learner_gave_it_or_by_its_index_from_an_older_learner():
    assert "actor_seed" not in GOOD.to_wire()  # an older learner's welcome
    got, _ = read_settings(GOOD.to_wire())
    assert got.actor_seed is None
    assert [got.seed_of(i) for i in range(3)] == [1001, 2001, 3001]  # every host's process 0 plays 1001
    given = dict(GOOD.to_wire(), actor_seed=2**62)
    got, ignored = read_settings(given)
    assert got.actor_seed == 2**62 and ignored == [] and got.to_wire() == given
    assert {got.seed_of(i) for i in range(3)} == {2**62}


def test_the_documents_env_table_lists_every_env_setting_with_its_default():
    """PROTOCOL.md's `settings.env` table is EnvConfig: the same fields, in order, at the same
    defaults, so a stranger's actor reads the types and ranges there."""
    import dataclasses
    import os
    import re

    from common.config import EnvConfig

    text = open(os.path.join(os.path.dirname(__file__), "..", "..", "protos", "PROTOCOL.md")).read()
    table = text[text.index("`settings.env` (the fields of"):]
    table = table[:table.index("\n\n", table.index("|---|"))]
    rows = re.findall(r"^\| `([a-z_]+)` \|[^|]*\|[^|]*\|([^|]+)\|$", table, re.M)
    fields = dataclasses.fields(EnvConfig)
    assert [name for name, _ in rows] == [f.name for f in fields]
    for (name, default), f in zip(rows, fields):
        want = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        shown = default.strip().strip("`")
        assert shown == (str(want).lower() if isinstance(want, bool) else str(want)), name
