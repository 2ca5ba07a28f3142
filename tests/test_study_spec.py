"""A study file is checked before anything runs: every key a setting of `doomfleet train`, every
range within the setting's own, and each mistake named with what to write instead; the
objective is read from a run's epoch rows as the file says."""
import os

import pytest

from common.config import ConfigError
from doomfleet.study.spec import objective, parse, preset_values

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HEAD = '[study]\npreset = "configs/basic.toml"\n'


def spec(text: str):
    return parse(HEAD + text, "s", ROOT)


def test_a_study_file_reads_its_preset_set_and_nested_search_keys():
    s = spec('trials = 3\nlast_epochs = 2\n[set]\nrun.epochs = 4\n[search]\ndqn.lr = {log = [1e-4, 1e-3]}\n'
             'env.action_repeat = {choices = [1, 2, 4]}\n'
             '[search.a3c]\nlr = {float = [1e-4, 1e-3]}\nrollout_steps = {int = [5, 20]}\n')
    assert [(d.key, d.kind) for d in s.space] == [("dqn.lr", "log"), ("env.action_repeat", "choices"), ("a3c.lr", "float"),
                                                 ("a3c.rollout_steps", "int")]
    cfg = s.settings()  # the preset with [set] over it
    assert cfg.env.scenario == "basic" and cfg.run.epochs == 4
    rows = [{"epoch": e, "eval/score_mean": v} for e, v in ((1, 1.0), (2, 3.0), (3, 5.0), (4, 9.0))]
    assert objective(s, rows) == 7.0  # the last two epochs' mean
    assert objective(s, rows[:3]) is None  # the run's last epoch not in yet
    assert preset_values(s) == {"dqn.lr": 2e-4, "env.action_repeat": 1, "a3c.lr": 3e-4, "a3c.rollout_steps": 16}
    assert preset_values(spec('[search]\ndqn.lr = {log = [1e-3, 1e-2]}\n')) is None  # the preset's 2e-4 is outside
    auc = spec('over = "auc"\n[set]\nrun.epochs = 4\n[search]\ndqn.lr = {log = [1e-4, 1e-3]}\n')
    assert objective(auc, rows) == 4.5


@pytest.mark.parametrize("text,said", [
    ("[search]\ndqn.nothing = {log = [1e-4, 1e-3]}\n", "nothing"),
    ("[search]\nnosuch.lr = {log = [1e-4, 1e-3]}\n", "unknown section [nosuch]"),
    ("[search]\ndqn.lr = {log = [0, 1e-3]}\n", "a log range must be above 0"),
    ("[search]\ndqn.lr = {log = [1e-3, 1e-4]}\n", "low < high"),
    ("[search]\ndqn.batch_size = {int = [0, 64]}\n", "batch_size"),  # below the setting's own minimum
    ("[search]\ndqn.lr = {between = [1, 2]}\n", "expected one of"),
    ("[search]\ndqn.lr = {choices = []}\n", "distinct values"),
    ("[search]\n", "names nothing to search"),
    ('over = "best"\n[search]\ndqn.lr = {log = [1e-4, 1e-3]}\n', "one of last, auc"),
    ("trails = 3\n[search]\ndqn.lr = {log = [1e-4, 1e-3]}\n", "does not know ['trails']"),
    ('objective = "losses/td_loss"\n[search]\ndqn.lr = {log = [1e-4, 1e-3]}\n', "epoch row's figure"),
    ("[serach]\n", "unknown table"),
    ('name = "../x"\n[search]\ndqn.lr = {log = [1e-4, 1e-3]}\n', "a plain name"),
])
def test_mistakes_in_a_study_file_are_named(text, said):
    with pytest.raises(ConfigError) as e:
        spec(text)
    assert said in str(e.value)


def test_a_study_is_the_same_with_more_trials_or_its_presets_comments_edited_and_not_otherwise():
    s = spec("trials = 8\n[search]\ndqn.lr = {log = [1e-4, 1e-3]}\n")
    with open(s.preset) as fh:
        text = fh.read()
    assert spec("trials = 20\n[search]\ndqn.lr = {log = [1e-4, 1e-3]}\n").identity() == s.identity()
    assert s.identity("# a new header\n" + text) == s.identity()
    assert s.identity(text.replace("lr = 2e-4", "lr = 3e-4")) != s.identity()
    assert spec("trials = 8\n[search]\ndqn.lr = {log = [1e-4, 2e-3]}\n").identity() != s.identity()
    assert spec("trials = 8\nseed = 2\n[search]\ndqn.lr = {log = [1e-4, 1e-3]}\n").identity() != s.identity()
