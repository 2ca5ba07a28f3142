"""Actors SIGKILLed at random moments and the learner SIGKILLed once, during DQN training; then
the replay memory is checked transition by transition against what the actors recorded
sending (--audit-dir): nothing half-written, mixed up, stitched or foreign, nothing lost from
the middle of an episode, and every killed actor replaced by one that rejoins with current
weights."""
import glob
import json
import os
import random
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import run_cmd, wait_until
from procs import actor_workers, metrics_rows, stop

from common.audit import RECORD, check_replay, read_audits
from common.checkpoint import replay_snapshot

pytestmark = pytest.mark.slow

# The learner trains while experience streams in and the kills happen, at a replay ratio of 0.25
# on one torch thread, not flat out on two beside three actors on a small machine: what is checked
# is the replay memory and the actors' weights, not how much it trains (it makes more updates so)
FLAGS = ["--env.scenario", "basic", "--env.max_episode_frames", "0", "--dqn.learning_starts", "200",
         "--dqn.batch_size", "16", "--dqn.replay_ratio", "0.25", "--dqn.replay_capacity", "100000",
         "--dqn.replay_snapshot", "true", "--run.publish_interval_s", "0.2", "--run.progress_interval_s", "0.5",
         "--run.checkpoint_interval_s", "3", "--run.total_observations", "100000000", "--service.actor_timeout_s", "3",
         "--run.torch_threads", "1"]


def rows(run_dir):
    return metrics_rows(run_dir) or [{}]


def table_file(run_dir) -> dict:
    """The learner's actors.json (written atomically: it is whole, or absent at the start), with
    the (wall-clock) time it was written."""
    try:
        with open(os.path.join(run_dir, "actors.json")) as fh:
            return json.load(fh)
    except FileNotFoundError:
        return {"time": 0.0, "actors": []}


def actor_table(run_dir) -> list:
    return table_file(run_dir)["actors"]


def test_random_sigkills_lose_and_mix_up_nothing(tmp_path, base_port):
    root, audit = str(tmp_path / "runs"), str(tmp_path / "audit")
    addr = ["--service.port", str(base_port)]
    learner_cmd = [sys.executable, "-m", "learner", *FLAGS, *addr, "--run.run_root", root]
    learner = subprocess.Popen(learner_cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    actors = subprocess.Popen([sys.executable, "-m", "actor", "--learner", f"tcp://127.0.0.1:{base_port}",
                               "--workers", "3", "--audit-dir", audit],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rng = random.Random(int(time.time()))
    kills, learner_kills = 0, 0
    killed = {}  # pid: when that worker was killed (time.time(), as the learner's table is stamped)
    dead = set()  # actors the learner's table showed dead (it forgets one silent for 10 actor timeouts,
    # 30 s here, so the table read at the end may no longer hold the last killed)
    try:
        wait_until(lambda: glob.glob(os.path.join(root, "*", "checkpoints", "latest.json")), 120, "a first checkpoint")
        (run_dir,) = glob.glob(os.path.join(root, "*"))
        wait_until(lambda: rows(run_dir)[-1].get("actors/live") == 3, 60, "three actors")
        # the churn itself, not a wait for anything: 30 s (or more, below) of kills at random moments
        end = time.time() + 30
        learner_kill_at = time.time() + rng.uniform(10, 18)
        while time.time() < end:
            time.sleep(rng.uniform(0.5, 3.0))
            workers = actor_workers(actors.pid)
            if workers:
                victim = rng.choice(workers)
                os.kill(victim, signal.SIGKILL)
                kills += 1
                killed[victim] = time.time()
            dead.update(a["actor_id"] for a in actor_table(run_dir) if not a["alive"])
            if learner_kills == 0 and time.time() > learner_kill_at:
                learner.kill()  # mid-training, no final checkpoint
                learner.wait()
                learner_kills += 1
                learner = subprocess.Popen([sys.executable, "-m", "learner", "--resume", run_dir, *addr],
                                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                # kills go on for 10 s once the resumed learner reports (on a slow day it takes
                # longer than the loop has left to come up, and then no actor it knew is killed)
                seen = len(rows(run_dir))
                wait_until(lambda: len(rows(run_dir)) > seen + 2, 120, "the resumed learner's rows")
                end = max(end, time.time() + 10)
        # the killed actors were replaced, and the replacements hold current weights
        killed_at = len(rows(run_dir))

        def a_killed_one(a: dict) -> bool:  # (not a newcomer given a killed one's pid again)
            return a["pid"] in killed and (a["joined"] or 0) <= killed[a["pid"]]

        def caught_up():
            table = table_file(run_dir)
            dead.update(a["actor_id"] for a in table["actors"] if not a["alive"])
            # the learner's own table, written since the last kill, shows none of the killed workers
            # alive: each it knew has been silent past its actor timeout (3 s). Until then it may
            # count a killed actor live, beside the two others, before its replacement joins as a fourth
            if table["time"] <= max(killed.values(), default=0.0) or any(
                    a["alive"] and a_killed_one(a) for a in table["actors"]):
                return False
            r = rows(run_dir)[killed_at:]  # (read after the table: as new as it, or newer)
            return r and r[-1].get("actors/live") == 3 and r[-1]["actors/version_min"] is not None and (
                r[-1]["run/weights_version"] - r[-1]["actors/version_min"] <= 10)

        def seen() -> str:
            table, r = table_file(run_dir), rows(run_dir)[-1:]
            keep = ("actors/live", "actors/version_min", "run/weights_version", "run/observations")
            return (f"three actors on current weights after the last kill (at {max(killed.values(), default=0):.1f}); "
                    f"the table at {table['time']:.1f}: {[(a['pid'], a['alive'], a['joined']) for a in table['actors']]}; "
                    f"the last row: {({k: r[0].get(k) for k in keep} if r else None)}")

        wait_until(caught_up, 60, seen)  # (on a loaded machine, beside the suite, 30 s was once too few)
        table = actor_table(run_dir)
        assert sum(a["alive"] for a in table) == 3 and dead, (table, dead)
        learner.send_signal(signal.SIGTERM)  # a final checkpoint with the replay memory
        assert learner.wait(60) == 0
    finally:
        stop(learner, actors)
    assert kills >= 10 and learner_kills == 1
    audits = read_audits(audit)
    assert len(os.listdir(audit)) > 3  # replacements sent experience too (a kill may hit one before it joins)
    snap = replay_snapshot(os.path.join(run_dir, "checkpoints"))
    report = check_replay(snap, audits)
    print(report)
    assert report["transitions"] > 1000
    assert report["expired"] == 0 and report["checked"] == report["transitions"]
    assert report["matched"] == report["checked"], report
    assert report["corrupted"] == report["foreign"] == report["duplicated"] == report["holes"] == 0, report
    # what was in flight from each killed actor (its send window) and what the killed learner
    # held since its last checkpoint is lost, always at the end of an episode's stream
    assert report["unheld_tail"] + report["unheld_episodes"] > 0
    # the same check from the command line
    r = run_cmd([sys.executable, "-m", "doomfleet.cli", "audit", run_dir, audit, "--json"], timeout=120)
    assert r.returncode == 0 and json.loads(r.stdout) == report, r.stderr
    held = set(snap["origins"][:, 0].tolist())

    def episodes_of(name):
        data = open(os.path.join(audit, name), "rb").read()
        return set(np.frombuffer(data[:len(data) - len(data) % RECORD.itemsize], RECORD)["episode"].tolist())

    contributor = next(f for f in sorted(os.listdir(audit)) if held & episodes_of(f))
    os.unlink(os.path.join(audit, contributor))  # one actor's records gone: its transitions are foreign
    r = run_cmd([sys.executable, "-m", "doomfleet.cli", "audit", run_dir, audit], timeout=120)
    assert r.returncode == 1 and "FAIL: foreign" in r.stderr, r.stderr
