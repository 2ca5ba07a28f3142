"""Typed config: thesis defaults, defaults < TOML < flags, strict validation, dict round trip."""
from __future__ import annotations

import argparse
import copy as copy_module
import json

import pytest

from common.config import Config, ConfigError, load_json, load_toml, merge
from common.flags import add_flags, flags_to_dict


def _parser():
    p = argparse.ArgumentParser()
    p.add_argument("--config", default=None)
    add_flags(p)
    return p


def _resolve(tmp_path, toml_text=None, argv=()):
    """defaults < TOML < flags, the way the CLI does it."""
    args = _parser().parse_args(list(argv))
    cfg = Config()
    if toml_text is not None:
        path = tmp_path / "run.toml"
        path.write_text(toml_text)
        merge(cfg, load_toml(str(path)), f"{path}: ")
    merge(cfg, flags_to_dict(args), "flag ")
    return cfg


# --------------------------------------------------------------------------------------------
# defaults
# --------------------------------------------------------------------------------------------

def test_defaults_are_the_thesis_values():
    c = Config()
    assert c.env.history == 6
    assert c.env.action_repeat == 6
    assert c.env.frame_skip == 1
    assert c.env.downsample == 2
    assert c.env.screen == "RES_160X120"
    assert c.env.reward_clip == "sign"
    assert c.env.delta_frames is False
    assert c.net.arch == "mnih2013"
    assert c.dqn.replay_capacity == 10_000
    assert c.dqn.batch_size == 64
    assert c.dqn.lr == pytest.approx(2e-5)
    assert c.dqn.rmsprop_alpha == pytest.approx(0.99)
    assert c.dqn.grad_clip == pytest.approx(10.0)
    assert c.dqn.learning_starts == 10_000
    assert c.dqn.epsilon_start == pytest.approx(1.0)
    assert c.dqn.epsilon_final == pytest.approx(0.1)
    assert c.dqn.epsilon_anneal_frames == 2_000_000
    assert c.dqn.eval_epsilon == pytest.approx(0.05)
    assert c.dqn.target_update_period == 1
    assert c.run.epochs == 20
    assert c.run.evaluate
    assert c.run.algo == "dqn"


def test_list_defaults_are_not_shared_between_instances():
    a, b = Config(), Config()
    a.env.buttons.append("ATTACK")
    assert b.env.buttons == []


# --------------------------------------------------------------------------------------------
# TOML and flags
# --------------------------------------------------------------------------------------------

def test_toml_overrides_defaults(tmp_path):
    cfg = _resolve(tmp_path, "[env]\nhistory = 4\ndelta_frames = true\n[dqn]\nlr = 1e-4\n")
    assert cfg.env.history == 4
    assert cfg.env.delta_frames is True
    assert cfg.dqn.lr == pytest.approx(1e-4)
    assert cfg.env.action_repeat == 6  # untouched


def test_toml_int_is_accepted_for_float_field(tmp_path):
    cfg = _resolve(tmp_path, "[dqn]\ngrad_clip = 5\n")
    assert cfg.dqn.grad_clip == 5.0 and type(cfg.dqn.grad_clip) is float


def test_flags_override_toml(tmp_path):
    cfg = _resolve(
        tmp_path, "[env]\nhistory = 4\naction_repeat = 3\n[dqn]\nbatch_size = 16\n",
        ["--env.history", "8", "--dqn.lr", "3e-4", "--env.delta_frames", "true",
         "--env.buttons", "ATTACK", "MOVE_LEFT", "--net.arch", "nature"],
    )
    assert cfg.env.history == 8             # flag beats TOML
    assert cfg.env.action_repeat == 3       # TOML, no flag
    assert cfg.dqn.batch_size == 16         # TOML, no flag
    assert cfg.dqn.lr == pytest.approx(3e-4)
    assert cfg.env.delta_frames is True
    assert cfg.env.buttons == ["ATTACK", "MOVE_LEFT"]
    assert cfg.net.arch == "nature"
    assert cfg.dqn.replay_capacity == 10_000  # default


def test_absent_flags_produce_no_overrides():
    args = _parser().parse_args([])
    assert flags_to_dict(args) == {}


def test_flags_to_dict_nests_by_section_and_ignores_plain_options():
    args = _parser().parse_args(["--config", "x.toml", "--run.seed", "7", "--dqn.gamma", "0.9"])
    assert flags_to_dict(args) == {"run": {"seed": 7}, "dqn": {"gamma": 0.9}}


@pytest.mark.parametrize("text,value", [("1", True), ("yes", True), ("ON", True), ("0", False),
                                        ("false", False), ("off", False)])
def test_bool_flag_spellings(text, value):
    assert flags_to_dict(_parser().parse_args(["--env.delta_frames", text])) == {"env": {"delta_frames": value}}


@pytest.mark.parametrize("argv", [
    ["--net.arch", "resnet"],           # bad choice
    ["--env.reward_clip", "clip"],      # bad choice
    ["--env.history", "six"],           # not an int
    ["--env.history", "6.5"],
    ["--env.delta_frames", "maybe"],    # not a bool
    ["--dqn.lr", "fast"],
    ["--env.nonexistent", "1"],         # unknown flag
])
def test_bad_flags_are_refused_by_argparse(argv, capsys):
    with pytest.raises(SystemExit):
        _parser().parse_args(argv)


def test_add_flags_of_some_sections_only():
    p = argparse.ArgumentParser()
    add_flags(p, sections=("env",))
    assert flags_to_dict(p.parse_args(["--env.history", "3"])) == {"env": {"history": 3}}
    with pytest.raises(SystemExit):
        p.parse_args(["--dqn.lr", "1e-3"])


# --------------------------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------------------------

def test_unknown_section_is_an_error(tmp_path):
    with pytest.raises(ConfigError, match="unknown section"):
        _resolve(tmp_path, "[learner]\nlr = 1.0\n")


def test_unknown_key_is_an_error(tmp_path):
    with pytest.raises(ConfigError, match="unknown key env.histroy"):
        _resolve(tmp_path, "[env]\nhistroy = 4\n")


def test_section_that_is_not_a_table_is_an_error(tmp_path):
    with pytest.raises(ConfigError, match="must be a table"):
        _resolve(tmp_path, "env = 3\n")


def test_top_level_that_is_not_a_table_is_an_error():
    with pytest.raises(ConfigError):
        merge(Config(), [1, 2], "")


@pytest.mark.parametrize("section,key,value", [
    ("env", "history", "6"),
    ("env", "history", 6.0),
    ("env", "history", True),       # bool is not an int here
    ("env", "delta_frames", 1),     # nor an int a bool
    ("env", "delta_frames", "true"),
    ("dqn", "lr", "2e-5"),
    ("dqn", "lr", True),
    ("env", "buttons", "ATTACK"),
    ("env", "scenario", 3),
    ("run", "seed", None),
])
def test_wrong_type_is_an_error(section, key, value):
    with pytest.raises(ConfigError, match=f"{section}.{key} must be"):
        merge(Config(), {section: {key: value}}, "")


@pytest.mark.parametrize("section,key,value", [
    ("net", "arch", "resnet"), ("env", "reward_clip", "clip"), ("a3c", "correction", "retrace"),
    ("dqn", "loss", "l1"),
])
def test_bad_choice_is_an_error(section, key, value):
    with pytest.raises(ConfigError, match="must be one of"):
        merge(Config(), {section: {key: value}}, "")


def test_error_message_names_the_origin(tmp_path):
    with pytest.raises(ConfigError, match="run.toml"):
        _resolve(tmp_path, "[bogus]\n")


def test_invalid_toml_is_a_config_error(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[env\nhistory = \n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_toml(str(path))


def test_missing_toml_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_toml(str(tmp_path / "nope.toml"))


def test_invalid_or_missing_json_is_a_config_error(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text("{not json")
    with pytest.raises(ConfigError, match="not valid JSON"):
        load_json(str(path))
    with pytest.raises(ConfigError, match="cannot read"):
        load_json(str(tmp_path / "nope.json"))


# --------------------------------------------------------------------------------------------
# dict round trip
# --------------------------------------------------------------------------------------------

def test_to_dict_from_dict_round_trip():
    c = Config()
    c.env.history = 4
    c.env.buttons = ["ATTACK", "TURN_LEFT"]
    c.env.delta_frames = True
    c.dqn.lr = 1e-3
    c.net.arch = "nature"
    c.run.seed = 99
    c.service.host = "0.0.0.0"
    d = c.to_dict()
    assert set(d) == {"env", "net", "dqn", "a3c", "run", "service", "policy", "group"}
    assert d["env"]["history"] == 4
    back = Config.from_dict(d)
    assert back == c
    assert back.to_dict() == d


def test_round_trip_through_json(tmp_path):
    c = Config()
    c.dqn.grad_clip = 0.0
    c.env.buttons = ["USE"]
    path = tmp_path / "config.json"
    path.write_text(json.dumps(c.to_dict()))
    assert Config.from_dict(load_json(str(path))) == c


def test_from_dict_of_defaults_is_default():
    assert Config.from_dict(Config().to_dict()) == Config()
    assert Config.from_dict({}) == Config()


def test_from_dict_validates():
    d = Config().to_dict()
    d["env"]["history"] = "6"
    with pytest.raises(ConfigError):
        Config.from_dict(d)
    d = Config().to_dict()
    d["extra"] = {}
    with pytest.raises(ConfigError):
        Config.from_dict(d)


@pytest.mark.parametrize("section,key,value", [
    ("dqn", "target_update_period", 0), ("env", "history", 0), ("run", "chunk_steps", 5000),
    ("dqn", "gamma", 1.5), ("service", "port", 70000), ("dqn", "replay_capacity", 0),
])
def test_out_of_range_values_are_refused_with_the_range(section, key, value):
    with pytest.raises(ConfigError, match=f"{section}.{key} must be"):
        Config.from_dict({section: {key: value}})


def test_a3c_defaults_are_the_thesis_values():
    a = Config().a3c
    assert (a.rollout_steps, a.entropy_beta, a.value_coef, a.lr, a.rmsprop_alpha, a.grad_clip) == (5, 0.01, 0.5, 2e-5, 0.99, 10.0)
    assert a.correction == "none"  # plain thesis A3C unless V-trace is asked for


# --------------------------------------------------------------------------------------------
# presets (configs/*.toml)
# --------------------------------------------------------------------------------------------

PRESETS = sorted((__import__("pathlib").Path(__file__).parents[2] / "configs").glob("*.toml"))


def test_the_presets_exist_for_the_race_and_the_thesis_task():
    assert {p.stem for p in PRESETS} >= {"basic", "defend_the_center", "deathmatch"}


@pytest.mark.parametrize("path", PRESETS, ids=lambda p: p.stem)
def test_a_preset_loads_and_names_only_what_it_changes_each_with_its_reason(path):
    data = load_toml(str(path))
    cfg = Config()
    merge(cfg, data, f"{path}: ")  # known sections and keys, right types and ranges
    defaults = Config().to_dict()
    for section, values in data.items():
        for key, value in values.items():
            assert value != defaults[section][key] or (section, key) in {("run", "algo"), ("env", "scenario")}, \
                f"{path.name}: [{section}] {key} is the default already"
    lines = [ln for ln in path.read_text().splitlines() if "=" in ln and not ln.lstrip().startswith("#")]
    for ln in lines:
        assert "#" in ln, f"{path.name}: say why: {ln}"


def test_options_beyond_the_thesis_default_to_the_thesis():
    c = Config()
    assert c.env.first_stack == "random" and c.env.reward_scale == 1.0
    assert c.dqn.n_step == 1 and not c.dqn.double and not c.dqn.dueling and c.dqn.optimizer == "rmsprop"
    assert c.dqn.loss == "mse" and c.a3c.optimizer == "rmsprop" and not c.dqn.normalize_input and not c.a3c.normalize_input


def test_an_added_section_is_a_table_flags_and_an_attribute_and_goes_again():
    """An algorithm's own section (its folder or a plugin registers it): [name] in a file,
    --name.field flags, cfg.name, in the written config; removed, a file naming it is refused."""
    import dataclasses

    from common.config import Section, opt, register_section, unregister_section

    @dataclasses.dataclass
    class Extra(Section):
        """an extra section"""
        rate: float = opt(0.5, "a rate", min=0.0, max=1.0)

    register_section("extra", Extra)
    try:
        cfg = Config.from_dict({"extra": {"rate": 0.25}})
        assert cfg.extra.rate == 0.25 and cfg.to_dict()["extra"] == {"rate": 0.25}
        assert Config().extra.rate == 0.5
        parser = argparse.ArgumentParser()
        add_flags(parser)
        merge(cfg, flags_to_dict(parser.parse_args(["--extra.rate", "0.75"])), "flag ")
        assert cfg.extra.rate == 0.75
        with pytest.raises(ConfigError, match="extra.rate must be between 0.0 and 1.0"):
            Config.from_dict({"extra": {"rate": 2.0}})
    finally:
        unregister_section("extra")
    with pytest.raises(ConfigError, match=r"unknown section \[extra\]"):
        Config.from_dict({"extra": {"rate": 0.25}})
    assert Config.from_dict({"extra": {"rate": 0.25}}, only_known=True).to_dict().keys() == Config().to_dict().keys()
    assert not hasattr(cfg, "nothing")  # a name no section has is no attribute (nothing made on first use)
    with pytest.raises(ValueError):
        unregister_section("env")


def test_a_section_is_registered_once_under_a_name_no_config_attribute_has():
    import dataclasses

    from common.config import Section, known_sections, register_section

    @dataclasses.dataclass
    class Other(Section):
        x: int = 1

    @dataclasses.dataclass
    class Plain:
        x: int = 1

    register_section("dqn", known_sections()["dqn"])  # the same class again: nothing changes
    for name, cls, error in (("dqn", Other, ValueError), ("env", Other, ValueError), ("sections", Other, ValueError),
                             ("to_dict", Other, ValueError), ("_x", Other, ValueError), ("plain", Plain, TypeError)):
        with pytest.raises(error):
            register_section(name, cls)
    assert "plain" not in known_sections()


def test_the_algorithms_sections_come_from_their_folders_after_env_and_net():
    from learner.algos.a3c.config import A3CConfig
    from learner.algos.dqn.config import DQNConfig

    c = Config()
    assert type(c.dqn) is DQNConfig and type(c.a3c) is A3CConfig
    assert c.sections[:2] == ("env", "net") and c.sections[-4:] == ("run", "service", "policy", "group")
    assert {"dqn", "a3c"} <= set(c.sections[2:-4])


def test_the_optimiser_settings_are_one_definition_with_each_algorithm_s_defaults():
    """lr, lr_final, rmsprop_*, grad_clip, optimizer and adam_eps: the same fields (help, bounds)
    in [dqn] and [a3c], defined once (learner/algos/optim_config.py), each at the thesis's value,
    Adam's epsilon its own per algorithm."""
    import dataclasses

    c = Config()
    shared = ("lr", "lr_final", "rmsprop_alpha", "rmsprop_eps", "grad_clip", "optimizer", "adam_eps")
    dqn, a3c = ({f.name: f for f in dataclasses.fields(s)} for s in (c.dqn, c.a3c))
    for name in shared:
        same = ("choices", "min", "max")
        assert all(dqn[name].metadata[k] == a3c[name].metadata[k] for k in same), name
    assert [getattr(c.dqn, n) for n in shared] == [2e-5, 0.0, 0.99, 1e-6, 10.0, "rmsprop", 1.5e-4]
    assert [getattr(c.a3c, n) for n in shared] == [2e-5, 0.0, 0.99, 1e-6, 10.0, "rmsprop", 1e-6]
    assert dqn["optimizer"].metadata["help"].count("--dqn.") == 2 and a3c["optimizer"].metadata["help"].count("--a3c.") == 2


# --------------------------------------------------------------------------------------------
# frozen once composed
# --------------------------------------------------------------------------------------------

def test_a_frozen_config_refuses_every_change_and_a_thawed_copy_takes_them():
    c = Config.from_dict({"dqn": {"lr": 1e-3}, "env": {"buttons": ["ATTACK"]}})
    assert c.freeze() is c and c.frozen
    for change in (lambda: setattr(c.dqn, "lr", 1.0), lambda: setattr(c.run, "seed", 2),
                   lambda: setattr(c, "env", type(c.env)()), lambda: c.env.buttons.append("USE"),
                   lambda: c.env.buttons.__setitem__(0, "USE"), lambda: delattr(c.net, "arch"),
                   lambda: merge(c, {"run": {"epochs": 3}}, "flag ")):
        with pytest.raises(ConfigError, match="read-only once the learner is composed"):
            change()
    assert c.dqn.lr == 1e-3 and c.run.seed == 1 and c.env.buttons == ["ATTACK"] and c.run.epochs == 20
    assert c.to_dict() == Config.from_dict(c.to_dict()).to_dict() and type(c.to_dict()["env"]["buttons"]) is list
    copy = c.thawed_copy()
    assert copy == c and not copy.frozen
    copy.dqn.lr, copy.run.seed = 0.5, 7
    copy.env.buttons.append("USE")
    assert (c.dqn.lr, c.run.seed, c.env.buttons) == (1e-3, 1, ["ATTACK"])  # the frozen one as it was
    assert Config.from_dict(c.to_dict()).dqn.lr == 1e-3  # a config rebuilt from it is mutable too
    deep = copy_module.deepcopy(c)
    assert deep == c and deep.frozen
    with pytest.raises(ConfigError, match="read-only"):
        deep.env.buttons.append("USE")
