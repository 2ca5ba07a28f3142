"""`doomfleet report` draws a PNG and writes a markdown table from run directories."""
import json
import subprocess
import sys

from learner.run.epochs import EpochLog


def make_run(folder, algo, scores, dqn=None, port=5555):
    folder.mkdir()
    (folder / "config.json").write_text(json.dumps({"env": {"scenario": "deathmatch"}, "run": {"algo": algo, "seed": 1},
                                                    "dqn": dqn or {}, "service": {"port": port}}))
    log = EpochLog(str(folder))
    for i, s in enumerate(scores, 1):
        log.append({"epoch": i, "observations": 1000 * i, "frames": 6000 * i, "train/score_mean": s - 1,
                    "eval/score_mean": s, "eval/score_std": 0.5, "eval/kills_mean": s / 2, "eval/length_mean": 90.0})
    log.close()
    return str(folder)


def test_report_draws_several_runs_on_one_figure_and_tabulates_them(tmp_path):
    dqn = make_run(tmp_path / "dqn", "dqn", [1.0, 2.0, 3.0])
    a3c = make_run(tmp_path / "a3c", "a3c", [0.5, 2.5])
    out = tmp_path / "cmp.png"
    r = subprocess.run([sys.executable, "-m", "doomfleet.cli", "report", dqn, a3c, "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    from PIL import Image

    with Image.open(out) as im:
        assert im.size[0] >= 800 and im.size[1] >= 600
    table = (tmp_path / "cmp.md").read_text()
    assert "dqn on deathmatch (seed 1)" in table and "a3c on deathmatch (seed 1)" in table
    assert "| 3.00 (3) |" in table and "| 2.50 (2) |" in table  # best eval score and its epoch
    assert table.strip() in r.stdout


def test_report_says_what_is_missing(tmp_path):
    r = subprocess.run([sys.executable, "-m", "doomfleet.cli", "report", str(tmp_path)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode != 0 and "not a doomfleet run directory" in r.stderr


def test_runs_alike_but_for_their_settings_are_named_by_what_sets_them_apart(tmp_path):
    from doomfleet.report import load_runs

    plain = make_run(tmp_path / "plain", "dqn", [1.0], {"prioritized": False, "replay_compress": "none"}, port=5555)
    ranked = make_run(tmp_path / "ranked", "dqn", [2.0], {"prioritized": True, "replay_compress": "none"}, port=6000)
    packed = make_run(tmp_path / "packed", "dqn", [2.5], {"prioritized": True, "replay_compress": "zlib"}, port=7000)
    a3c = make_run(tmp_path / "a3c", "a3c", [0.5])
    names = list(load_runs([plain, ranked, packed, a3c]))
    assert names == ["dqn on deathmatch (seed 1) [dqn.prioritized=false, dqn.replay_compress=none]",
                     "dqn on deathmatch (seed 1) [dqn.prioritized=true, dqn.replay_compress=none]",
                     "dqn on deathmatch (seed 1) [dqn.prioritized=true, dqn.replay_compress=zlib]",
                     "a3c on deathmatch (seed 1)"]  # the port differs too, but says nothing of the run
    twins = [make_run(tmp_path / "twin1", "a3c", [1.0]), make_run(tmp_path / "twin2", "a3c", [1.0])]
    assert list(load_runs(twins)) == ["a3c on deathmatch (seed 1)", "a3c on deathmatch (seed 1) #2"]


def test_runs_that_differ_only_in_seed_are_one_agent_with_rliables_iqm_and_interval(tmp_path):
    """Three seeds of one setting and one run of another: the three are one agent, its figure per
    epoch the IQM over the seeds with a 95% stratified-bootstrap interval, rliable's own on the
    same numbers (its 50,000 resamples, numpy's global stream seeded as the report seeds its own)."""
    import re

    import numpy as np
    from rliable import library, metrics

    from common.intervals import REPS, SEED

    scores = {1: [1.0, 4.0, 6.5], 2: [2.0, 3.0, 9.0], 3: [0.5, 5.5, 7.0]}
    seeds = []
    for seed, s in scores.items():
        d = make_run(tmp_path / f"seed{seed}", "dqn", s, port=5555 + seed)
        cfg = json.loads((tmp_path / f"seed{seed}" / "config.json").read_text())
        cfg["run"]["seed"] = seed
        (tmp_path / f"seed{seed}" / "config.json").write_text(json.dumps(cfg))
        seeds.append(d)
    other = make_run(tmp_path / "other", "dqn", [3.0, 3.0], {"lr": 0.01})
    out = tmp_path / "seeds.png"
    r = subprocess.run([sys.executable, "-m", "doomfleet.cli", "report", *seeds, other, "--out", str(out)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = (tmp_path / "seeds.md").read_text()
    agent = "dqn on deathmatch (seeds 1, 2, 3)"
    rows = {int(m[1]): (float(m[2]), float(m[3]), float(m[4]), int(m[5])) for m in re.finditer(
        rf"^\| {re.escape(agent)} \| (\d+) \| [^|]+ \| [^|]+ \| (-?[\d.]+) \[(-?[\d.]+), (-?[\d.]+)\] \| [^|]+ \| [^|]+ \| (\d) \|$",
        table, re.M)}
    assert sorted(rows) == [1, 2, 3], table
    for epoch in (3,):  # rliable at its default 50,000 resamples takes seconds: one epoch of the three
        x = np.array([[scores[s][epoch - 1]] for s in scores])
        np.random.seed(SEED)
        point, ci = library.get_interval_estimates({"a": x}, lambda v: np.array([metrics.aggregate_iqm(v)]), reps=REPS)
        want = tuple(round(float(v), 2) for v in (point["a"][0], ci["a"][0, 0], ci["a"][1, 0]))
        assert rows[epoch] == (*want, 3), (epoch, rows[epoch], want)
    assert f"| {agent} | 3 | 3 |" in table  # the agent's summary: 3 seeds, 3 epochs
    assert "| dqn on deathmatch (seed 1) | 2 | 2,000 |" in table  # the other setting: a run on its own
