"""Epoch rows: train and eval halves merged into epochs.jsonl, epochs.csv and TensorBoard; an
evaluator's output is checked before it is used; unfinished epochs are found again on restart."""
import csv
import json
import math

import pytest

from learner.run.epochs import EVAL_KEYS, EpochLog, read_eval, read_rows, write_train
from learner.run.evaluations import Evaluations


def eval_file(path, **over):
    summary = {k: 1.0 for k in EVAL_KEYS}
    summary.update({"eval/action_ATTACK": 0.5}, **over)
    path.write_text(json.dumps({"summary": summary, "episodes": []}))
    return str(path)


def test_an_epoch_row_joins_train_and_eval_figures_in_every_format(tmp_path):
    log = EpochLog(str(tmp_path))
    ev = Evaluations(log, str(tmp_path / "config.json"), 100, 1, enabled=True)
    for epoch in (1, 2):
        write_train(log, epoch, {"observations": 500 * epoch, "frames": 3000 * epoch, "train/score_mean": -1.5 * epoch})
        eval_file(tmp_path / "epochs" / f"epoch_{epoch:04d}.eval.json", **{"eval/score_mean": 2.0 * epoch})
        ev.add(epoch)
    ev.poll()  # both results exist already (as after a restart): no evaluator is started
    assert not ev.busy
    rows = read_rows(str(tmp_path / "epochs.jsonl"))
    assert [r["epoch"] for r in rows] == [1, 2]
    assert rows[1]["observations"] == 1000 and rows[1]["eval/score_mean"] == 4.0
    assert rows[1]["train/score_mean"] == -3.0 and rows[1]["eval/action_ATTACK"] == 0.5
    with open(tmp_path / "epochs.csv", newline="") as fh:
        table = list(csv.DictReader(fh))
    assert [float(r["eval/score_mean"]) for r in table] == [2.0, 4.0]
    assert set(EVAL_KEYS) <= set(table[0])
    log.close()
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(tmp_path / "tb"))
    acc.Reload()
    assert [(e.step, e.value) for e in acc.Scalars("eval/score_mean")] == [(500, 2.0), (1000, 4.0)]
    assert "train/score_mean" in acc.Tags()["scalars"]


@pytest.mark.parametrize("content", [
    "not json", "[1, 2]", json.dumps({"summary": {"eval/score_mean": 1.0}}),
    json.dumps({"summary": {**{k: 1.0 for k in EVAL_KEYS}, "eval/score_mean": "NaN"}}),
])
def test_an_unusable_evaluation_result_is_refused_with_a_reason(tmp_path, content):
    p = tmp_path / "e.json"
    p.write_text(content)
    with pytest.raises(ValueError):
        read_eval(str(p))


def test_non_finite_figures_become_empty_and_a_bad_result_still_gives_a_row(tmp_path):
    p = eval_file(tmp_path / "ok.json", **{"eval/action_ATTACK": math.inf})
    assert read_eval(p)["eval/action_ATTACK"] is None  # an optional figure that is not a number is dropped
    with pytest.raises(ValueError, match="items_mean"):  # a required one refuses the file
        read_eval(eval_file(tmp_path / "bad.json", **{"eval/items_mean": math.inf}))
    log = EpochLog(str(tmp_path))
    write_train(log, 1, {"observations": 10})
    (tmp_path / "epochs" / "epoch_0001.eval.json").write_text("{torn")
    ev = Evaluations(log, "unused", 10, 1, enabled=True)
    ev.add(1)
    ev.poll()
    (row,) = log.rows()
    assert row["observations"] == 10 and "eval/score_mean" not in row and ev.failures == 1


def test_epochs_without_a_row_are_pending_after_a_restart(tmp_path):
    log = EpochLog(str(tmp_path))
    for epoch in (1, 2, 3):
        write_train(log, epoch, {"observations": epoch})
    log.append({"epoch": 1, "observations": 1})
    with open(log.jsonl, "a") as fh:
        fh.write('{"epoch": 2, "observ')  # a torn last line is skipped
    ev = Evaluations(log, "unused", 10, 1, enabled=False)
    ev.pending_from_disk(last_epoch=2)  # epoch 3's checkpoint never landed: it will end again
    assert ev.queue == [2]
    ev.poll()
    assert [r["epoch"] for r in log.rows()] == [1, 2]
