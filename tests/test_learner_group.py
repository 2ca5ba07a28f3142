"""A group of 2 learners (`--group.learners 2`: torchrun's agent starts both ranks; gloo on
loopback) trains DQN on basic with 2 actors given rank 0's address: rank 0 places one on each
rank, both ranks read experience and train, every update is the group's, and they end with the
same counters, the same weights and the same version. The group resumes from its checkpoints,
and a rank killed outright brings the group back from the last turn both ranks hold, the same
actor processes rejoining their ranks."""
import glob
import os
import re
import signal
import subprocess
import sys

import pytest
import torch
from conftest import wait_until

from common import checkpoint
from learner.catalogue import catalogue
from learner.telemetry import families
from procs import children, metrics_rows, runs, stop
from test_metric_names import page_names

pytestmark = pytest.mark.slow

SMALL = ["--env.scenario", "basic", "--env.max_episode_frames", "0", "--dqn.learning_starts", "200",
         "--dqn.batch_size", "16", "--dqn.replay_ratio", "0.25", "--run.publish_interval_s", "0.2",
         "--run.progress_interval_s", "0.5", "--run.evaluate", "false", "--service.policy_service", "false"]
RESUMED = re.compile(r"resumed run at (\d+) observations, (\d+) updates")


def group(run: str, base_port: int, *flags: str, resume: bool = False) -> subprocess.Popen:
    where = ["--resume", run] if resume else ["--run-dir", run]
    return subprocess.Popen([sys.executable, "-m", "learner", *SMALL, *where, "--service.port", str(base_port),
                             "--group.learners", "2", "--group.port_stride", "4", *flags],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "GLOO_SOCKET_IFNAME": "lo"})


def actors(base_port: int) -> list:
    """Two actor processes, both given rank 0's address."""
    return [subprocess.Popen([sys.executable, "-m", "actor", "--learner", f"tcp://127.0.0.1:{base_port}",
                              "--workers", "1"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            for _ in range(2)]


def to_the_end(learner, acts, timeout=300) -> tuple:
    try:
        out, _ = learner.communicate(timeout=timeout)
        acts_out = [a.communicate(timeout=60)[0] for a in acts]
    finally:
        stop(learner, *acts)
    assert learner.returncode == 0, out[-4000:]
    assert [a.returncode for a in acts] == [0, 0], acts_out  # each left when its rank told it the run is over
    return out, acts_out


def ranks_agree(run: str) -> dict:
    """The ranks' last rows and final checkpoints hold the same counters, weights and version."""
    first, second = metrics_rows(run)[-1], metrics_rows(os.path.join(run, "rank1"))[-1]
    for key in ("run/observations", "run/frames", "run/episodes", "run/updates", "run/weights_version"):
        assert first[key] == second[key], key  # the group's counters, on every rank
    a = checkpoint.load_latest(os.path.join(run, "checkpoints"))
    b = checkpoint.load_latest(os.path.join(run, "rank1", "checkpoints"))
    assert a["counters"] == b["counters"] | {"elapsed_s": a["counters"]["elapsed_s"]}
    assert a["run_id"] == b["run_id"] == "run"
    for key, tensor in a["algo"]["online"].items():  # aligned at each checkpoint: to the last bit
        assert torch.equal(tensor, b["algo"]["online"][key]), key
    # and between checkpoints, rank 1 took the same steps as rank 0, to rounding
    assert max(r["group/drift"] for r in metrics_rows(os.path.join(run, "rank1"))) < 1e-5
    return first


def rank_process(agent: int, rank: int) -> int | None:
    """The pid of the given rank among torchrun's agent's children (their environment says)."""
    for pid in children(agent):
        try:
            with open(f"/proc/{pid}/environ", "rb") as fh:
                env = dict(kv.split(b"=", 1) for kv in fh.read().split(b"\0") if b"=" in kv)
        except OSError:
            continue
        if env.get(b"RANK") == str(rank).encode() and b"TORCHELASTIC_RUN_ID" in env:
            return pid
    return None


def updates_held(ckpt_dir: str) -> set:
    return {int(os.path.basename(f).split("_")[2]) for f in glob.glob(os.path.join(ckpt_dir, "ckpt_*.pt"))}


def test_two_learners_train_as_one_resume_as_one_and_come_back_from_a_killed_rank(tmp_path, base_port):
    """One group's life in two runs (one test: the second run needs the first's checkpoints, and
    a group's start costs its processes' imports): train, then --resume, during which rank 1 is
    killed outright."""
    run = str(tmp_path / "run")
    first_out, _ = to_the_end(group(run, base_port, "--run.total_observations", "800"), actors(base_port))
    last = ranks_agree(run)
    # the group's metric family: what a rank's row gives its Prometheus endpoint is what
    # docs/metrics.md lists (the other families: tests/test_metric_names.py)
    served = {f.name for f in families(metrics_rows(os.path.join(run, "rank1"))[-1], catalogue())}
    assert {n for n in served if n.startswith("doomfleet_group_")} == {prom for _, prom in page_names()["group"]}
    assert last["run/observations"] >= 800 and last["run/updates"] > 0
    for rank_dir in (run, os.path.join(run, "rank1")):  # both ranks read their own actor's experience
        assert any(r["actors/live"] == 1 for r in metrics_rows(rank_dir)), rank_dir
    assert "rank 1 of a group of 2 learners" in first_out

    # --resume RUN: each rank from its own final checkpoint, the group's counters going on; once
    # both ranks have checkpointed a newer turn, rank 1 is SIGKILLed (no final checkpoint, no
    # goodbye): torchrun's agent restarts the group, which comes back from the newest turn both
    # ranks hold, and the same actor processes rejoin their ranks
    n_before = len(metrics_rows(run))
    # 1,000 observations more: the group fills its replay again (it has no snapshot) after the
    # resume and once more after the kill, then needs updates past those seen before the kill
    learner = group(run, base_port, "--run.total_observations", "1800", "--run.checkpoint_interval_s", "1", resume=True)
    acts = actors(base_port)
    try:
        def going() -> bool:
            newer = [u for u in updates_held(os.path.join(run, "rank1", "checkpoints")) if u > last["run/updates"]]
            return bool(newer) and any(r["run/updates"] > last["run/updates"] + 10
                                       for r in metrics_rows(os.path.join(run, "rank1")))

        wait_until(going, 150, "the resumed group to get going (a newer checkpoint on rank 1)", every=0.5)
        victim = rank_process(learner.pid, 1)
        assert victim is not None, "torchrun's rank 1 not found"
        os.kill(victim, signal.SIGKILL)
        wait_until(lambda: not runs(victim), 30, "the killed rank 1 gone (it writes no checkpoint more)", every=0.05)
        # the turns both ranks hold: rank 1 writes no more, and rank 0 only newer ones
        held = updates_held(os.path.join(run, "rank1", "checkpoints")) & updates_held(os.path.join(run, "checkpoints"))
        n_killed = {d: len(metrics_rows(d)) for d in (run, os.path.join(run, "rank1"))}
        most_before = max(r["run/updates"] for d in n_killed for r in metrics_rows(d))
    except BaseException:
        stop(learner, *acts)
        raise
    out, acts_out = to_the_end(learner, acts)
    assert all("restarting" not in a for a in acts_out)  # the same actor processes and workers carried on
    resumed = RESUMED.findall(out)
    assert len(resumed) == 4, out[-3000:]  # both ranks resumed, then both came back after the kill
    assert resumed[0] == resumed[1] and resumed[2] == resumed[3], resumed  # each time at one turn
    assert int(resumed[0][0]) == last["run/observations"] and int(resumed[0][1]) == last["run/updates"]
    assert int(resumed[2][1]) == max(held) > last["run/updates"], (resumed, held)
    end = ranks_agree(run)
    assert end["run/observations"] >= 1800 and end["run/updates"] > most_before
    after = metrics_rows(run)[n_before:]
    assert min(r["run/observations"] for r in after) >= last["run/observations"]  # nothing counted again
    assert min(r["run/weights_version"] for r in after) >= last["run/weights_version"]
    for d, n in n_killed.items():  # each rank's actor rejoined it once the group was back
        again = [r for r in metrics_rows(d)[n:] if r["run/updates"] > most_before]
        assert again and any(r["actors/live"] == 1 for r in again), d
