"""A learner whose run directory's disk fills (a small tmpfs, filled to the last byte while it
trains): it says so, keeps its last good checkpoint, trains on, writes again once there is room,
and finishes its run; metrics.jsonl keeps whole lines throughout. Then its final checkpoint is
damaged on disk: the learner resumed passes over it, says so, and carries the run on from the
newest checkpoint that is whole."""
import glob
import json
import os
import subprocess
import sys

import pytest
from conftest import text_of, wait_until
from procs import learner_and_actors_to_the_end, metrics_rows, stop

from common.checkpoint import load_file, load_latest

pytestmark = pytest.mark.slow

FLAGS = ["--env.scenario", "basic", "--env.max_episode_frames", "0", "--dqn.learning_starts", "200",
         "--dqn.batch_size", "16", "--dqn.replay_ratio", "0.25", "--run.checkpoint_interval_s", "1",
         "--run.progress_interval_s", "0.5", "--run.evaluate", "false"]


@pytest.fixture
def small_disk(tmp_path):
    """A 24 MB tmpfs of the test's own (root's mount; skipped where this process may not mount)."""
    where = tmp_path / "disk"
    where.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=24m", "tmpfs", str(where)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({r.stderr.strip()[:200]}): a full disk needs one; run as root "
                    "with CAP_SYS_ADMIN")
    yield where
    subprocess.run(["umount", "-l", str(where)], capture_output=True)


def fill(folder) -> str:
    """A file that takes every byte left on folder's file system."""
    path = os.path.join(folder, "filler")
    with open(path, "wb") as fh:
        try:
            while True:
                fh.write(b"\0" * (1 << 20))
                fh.flush()
        except OSError:
            pass
    return path


def test_a_full_disk_loses_rows_not_the_run(small_disk, base_port):
    run_dir, log = str(small_disk / "run"), small_disk.parent / "learner.log"
    with open(log, "w") as fh:
        learner = subprocess.Popen([sys.executable, "-m", "learner", *FLAGS, "--run.total_observations", "3000",
                                    "--run-dir", run_dir, "--service.port", str(base_port)], stdout=fh,
                                   stderr=subprocess.STDOUT)
    actors = subprocess.Popen([sys.executable, "-m", "actor", "--learner", f"tcp://127.0.0.1:{base_port}",
                               "--workers", "1"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ckpts = os.path.join(run_dir, "checkpoints")

    def periodic() -> list:
        return sorted(glob.glob(os.path.join(ckpts, "ckpt_*.pt")))

    try:
        wait_until(lambda: len(periodic()) >= 2 and any(r["run/updates"] > 0 for r in metrics_rows(run_dir)), 120,
                   "two checkpoints and training going")
        filler = fill(small_disk)
        said = lambda: text_of(log).count("No space left on device")  # noqa: E731
        before = said()
        wait_until(lambda: said() >= before + 2, 60, lambda: f"the learner to say the disk is full:\n{text_of(log)[-3000:]}")
        assert learner.poll() is None, text_of(log)[-3000:]
        good = load_latest(ckpts)  # the last good checkpoint, whole and as latest.json names it
        assert good["counters"]["observations"] > 0
        os.unlink(filler)
        wait_until(lambda: load_latest(ckpts)["counters"]["observations"] > good["counters"]["observations"], 60,
                   lambda: f"a checkpoint once there is room:\n{text_of(log)[-3000:]}")
        learner.wait(180)
        actors.wait(60)
    finally:
        stop(learner, actors)
    out = text_of(log)
    assert learner.returncode == 0, out[-3000:]
    assert "final checkpoint" in out and "training goes on" in out
    with open(os.path.join(run_dir, "metrics.jsonl")) as fh:
        rows = [json.loads(line) for line in fh]  # every line whole: a row the disk refused left nothing
    assert rows[-1]["run/observations"] >= 3000
    assert rows[-1]["run/checkpoint_failures"] + rows[-1]["run/write_failures"] > 0
    assert not [f for f in os.listdir(ckpts) if f.startswith(".tmp-")]  # no half-written file left

    # the final checkpoint damaged between restarts (a bad sector, a copy cut short)
    final = json.load(open(os.path.join(ckpts, "latest.json")))["file"]
    newest_whole = max((f for f in periodic() if os.path.basename(f) != final), key=os.path.getmtime)
    whole = load_file(newest_whole)["counters"]
    with open(os.path.join(ckpts, final), "r+b") as fh:
        fh.seek(os.path.getsize(os.path.join(ckpts, final)) // 2)
        fh.write(b"\xff" * 256)
    (rc, out), _ = learner_and_actors_to_the_end(
        [sys.executable, "-m", "learner", "--resume", run_dir, "--service.port", str(base_port),
         "--run.total_observations", str(rows[-1]["run/observations"] + 300)],
        [sys.executable, "-m", "actor", "--learner", f"tcp://127.0.0.1:{base_port}", "--workers", "1"], timeout=180)
    assert rc == 0, out[-3000:]
    assert f"checkpoint {final} cannot be used" in out, out[-3000:]
    assert f"resuming from {os.path.basename(newest_whole)}" in out, out[-3000:]
    assert f"at {whole['observations']} observations" in out, out[-3000:]
