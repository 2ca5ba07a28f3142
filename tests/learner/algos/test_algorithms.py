"""The algorithm registry: the thesis's epoch and evaluation sizes per algorithm, budgets, steps
per message, network descriptions, and that every trainer has the roles the service uses."""
import pytest

from common.config import Config, ConfigError
from common.devices import resolve
from learner.algos import registry
from learner.algos.base import Explores, Paced, Replays, Trainer
from protos.experience import ObsSpec

SPEC = ObsSpec(60, 80, 6, 6, 3)


def test_dqn_epochs_and_evaluations_are_the_thesis_s():
    c = Config()
    assert registry.epoch_size(c) == 50_000 and registry.eval_size(c) == 10_000  # 5.4, DQN


def test_a3c_epochs_and_evaluations_are_the_thesis_s_longer_ones():
    c = Config()
    c.run.algo = "a3c"
    assert registry.epoch_size(c) == 800_000 and registry.eval_size(c) == 100_000  # 5.4
    assert registry.run_budget(c) == 20 * 800_000
    c.run.epoch_observations, c.run.eval_observations = 300, 60
    assert registry.epoch_size(c) == 300 and registry.eval_size(c) == 60


def test_default_budget_is_epochs_times_epoch_observations():
    c = Config()
    assert registry.run_budget(c) == 20 * 50_000
    c.run.total_observations = 123
    assert registry.run_budget(c) == 123


def test_steps_per_message_are_a3c_rollouts_or_dqn_chunks():
    c = Config.from_dict({"run": {"algo": "a3c"}})
    assert registry.of(c).steps_per_message(c) == 5
    assert registry.of(Config()).steps_per_message(Config()) == 8


def test_an_unknown_algorithm_is_a_clear_error():
    with pytest.raises(ConfigError, match=r"unknown algorithm 'ppo' \(--run.algo\); known: dqn, a3c, random"):
        registry.get("ppo")


def test_network_descriptions_name_their_head():
    c = Config()
    net, spec = registry.of(c).network(c, SPEC)
    assert net == {"arch": "mnih2013", "head": "q", "history": 6, "height": 60, "width": 80, "n_actions": 3}
    assert spec == SPEC
    c.run.algo, c.a3c.lstm_size = "a3c", 32
    net, spec = registry.of(c).network(c, SPEC)
    assert net["head"] == "lstm_actor_critic" and net["lstm_size"] == 32
    assert (spec.lstm_layers, spec.lstm_size) == (1, 32)
    c.run.algo, c.dqn.dueling = "dqn", True
    assert registry.of(c).network(c, SPEC)[0]["head"] == "dueling"
    c.run.algo = "random"  # a baseline never has weights: its network is none at all
    assert registry.of(c).network(c, SPEC)[0]["head"] == "uniform"


@pytest.mark.parametrize("name,roles", [("dqn", {Explores, Paced, Replays}), ("a3c", set())])
def test_each_trainer_has_the_roles_it_claims_and_no_others(name, roles):
    c = Config()
    c.run.algo, c.a3c.lstm_size, c.dqn.replay_capacity = name, 16, 100
    algorithm = registry.of(c)
    net, spec = algorithm.network(c, SPEC)
    trainer = algorithm.trainer(c, net, spec, resolve("cpu"))
    assert isinstance(trainer, Trainer)
    assert {r for r in (Explores, Paced, Replays) if isinstance(trainer, r)} == roles
    assert algorithm.policy_key in trainer.state_dict()  # checkpoints name the acting network by it


def test_the_baseline_trains_nothing_and_has_sizes_of_its_own():
    assert not registry.get("random").trains and registry.get("dqn").trains
    c = Config.from_dict({"run": {"algo": "random"}})
    assert registry.epoch_size(c) == 50_000 and registry.eval_size(c) == 10_000  # 5.4: beside DQN's


def test_the_welcome_lists_the_arrays_each_algorithm_takes():
    c = Config()
    assert registry.actor_settings(c, registry.get("dqn")).arrays == ("frames", "actions", "rewards", "raw_rewards")
    assert registry.actor_settings(c, registry.get("a3c")).arrays[4:] == ("behaviour_logp", "lstm_h", "lstm_c")
    assert registry.get("dqn").eval_epsilon(c) == c.dqn.eval_epsilon  # thesis 5.4's 0.05


def test_an_algorithm_sets_the_actor_settings_and_checks_that_are_its_own():
    """priority_gamma is DQN's (its gamma), in the welcome of a DQN run; the gate's check of each
    array comes from the record that asks for it."""
    c = Config.from_dict({"dqn": {"gamma": 0.9, "actor_priorities": True}, "a3c": {"gamma": 0.5}})
    dqn, a3c = registry.get("dqn"), registry.get("a3c")
    assert registry.actor_settings(c, dqn).priority_gamma == 0.9
    assert registry.actor_settings(c, dqn).arrays[4:] == ("priorities",)
    assert registry.actor_settings(c, a3c).priority_gamma == 0.99  # the settings' default: A3C computes none
    assert dqn.rules(c, SPEC).check_of("priorities").low == 0.0
    spec = a3c.network(c, SPEC)[1]
    rules = a3c.rules(c, spec)
    assert rules.check_of("behaviour_logp").high is not None and rules.check_of("lstm_c").shape(spec) == (1, 256)


def test_each_algorithm_s_part_of_the_progress_line_is_its_own():
    row = {"replay/size": 10, "replay/capacity": 100, "charts/epsilon": 0.5,
           "losses/entropy": 1.0, "losses/value_loss": 0.25}
    assert registry.get("dqn").progress(row) == ["replay 10/100", "eps 0.500"]
    assert registry.get("a3c").progress(row) == ["entropy 1.000", "value loss 0.2500"]
    assert registry.get("random").progress(row) == [] and registry.get("dqn").progress({}) == []


def test_an_unknown_name_loads_the_plugins_first(monkeypatch):
    """A plugin named by DOOMFLEET_PLUGINS registers an algorithm the registry did not list;
    asking for that name loads it (once)."""
    import sys
    import types

    from common import plugins
    from learner.algos.base import Algorithm

    module = types.ModuleType("a_plugin_of_this_test")
    calls = []

    def register():
        calls.append(1)
        registry.register(Algorithm("plugged", lambda cfg, spec: ({}, spec), None, None, 10, 5, lambda cfg: 1))

    module.register = register
    monkeypatch.setitem(sys.modules, "a_plugin_of_this_test", module)
    monkeypatch.setenv(plugins.ENV, "a_plugin_of_this_test:register")
    try:
        assert registry.get("plugged").eval_observations == 5 and calls == [1]
        assert registry.get("plugged") and plugins.load() == [] and calls == [1]
        assert "a_plugin_of_this_test:register" in plugins.loaded()
    finally:
        registry.unregister("plugged")
        plugins._loaded.pop("a_plugin_of_this_test:register", None)


def test_a_plugin_that_cannot_load_is_named(monkeypatch):
    from common import plugins

    monkeypatch.setenv(plugins.ENV, "no_such_module_anywhere")
    with pytest.raises(plugins.PluginError, match="no_such_module_anywhere.*ModuleNotFoundError"):
        registry.get("nothing_registers_this")
