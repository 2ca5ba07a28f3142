"""A learner and 2 actor processes over real loopback sockets, for a bounded number of frames."""
import glob
import json
import os
import re
import signal
import subprocess
import sys
import urllib.error
import urllib.request

import pytest
from conftest import run_cmd, text_of, wait_until
from procs import actor_workers, alive, descendants, engines_of, learner_and_actors_to_the_end, metrics_rows, stop
from prometheus_client.parser import text_string_to_metric_families

from learner.catalogue import catalogue

pytestmark = pytest.mark.slow

SMALL = ["--env.scenario", "basic", "--env.max_episode_frames", "0", "--dqn.learning_starts", "200",
         "--dqn.batch_size", "16", "--dqn.replay_ratio", "0", "--run.publish_interval_s", "0.2",
         "--run.progress_interval_s", "0.5"]


def rows(run_dir):
    return metrics_rows(run_dir)


def the_run_once(root, going):
    """The run directory under root once going(it) holds; None before."""
    runs = glob.glob(os.path.join(root, "basic__dqn__*"))
    return runs[0] if runs and going(runs[0]) else None


def only_run(root):
    runs = glob.glob(os.path.join(root, "basic__dqn__*"))
    assert len(runs) == 1, runs
    return runs[0]


def test_learner_and_two_actor_processes_train_and_spread_weights(tmp_path, base_port):
    root = str(tmp_path)
    (rc, out), (actors_rc, actor_out) = learner_and_actors_to_the_end(
        [sys.executable, "-m", "learner", *SMALL, "--run.total_observations", "1200", "--run.run_root", root,
         "--service.port", str(base_port)],
        [sys.executable, "-m", "actor", "--learner", f"tcp://127.0.0.1:{base_port}", "--workers", "2"])
    assert rc == 0, out[-3000:]
    assert actors_rc == 0, actor_out[-3000:]  # the actors leave when told the run is over
    run_dir = only_run(root)
    last = rows(run_dir)[-1]
    assert last["run/observations"] >= 1200  # transitions arrived
    assert last["run/frames"] >= 1200 * 6
    assert last["run/updates"] > 0  # training happened
    assert last["run/episodes"] > 0
    assert last["wire/rejected"] == 0
    # new weight versions reached both actors: each reports a version past the first broadcast
    seen = [r for r in rows(run_dir) if r["actors/live"] == 2 and (r["actors/version_min"] or 0) > 1]
    assert seen, "no metrics row shows both actors running with trained weights"
    assert "actors 2" in out  # the progress line shows connected actors
    assert os.path.isfile(os.path.join(run_dir, "checkpoints", "latest.json"))
    with open(os.path.join(run_dir, "config.json")) as fh:
        assert json.load(fh)["env"]["scenario"] == "basic"
    # Started again after its end, as a restart policy or a rescheduled job would, the learner
    # says the run is over and exits 0 at once: no training, no checkpoint more.
    folder = os.path.join(run_dir, "checkpoints")
    before = {f: os.stat(os.path.join(folder, f)).st_mtime_ns for f in os.listdir(folder)}
    r = run_cmd([sys.executable, "-m", "learner", "--run-dir", run_dir, "--service.port", str(base_port)], timeout=120)
    assert r.returncode == 0 and "is over (" in r.stderr, r.stderr[-3000:]
    assert {f: os.stat(os.path.join(folder, f)).st_mtime_ns for f in os.listdir(folder)} == before


def test_train_resume_continues_counters(tmp_path, base_port, doomfleet_cmd):
    root = str(tmp_path)
    common = [*SMALL, "--run.run_root", root, "--service.port", str(base_port), "--workers", "1"]
    r = run_cmd([*doomfleet_cmd, "train", *common, "--run.total_observations", "400"], timeout=180)
    assert r.returncode == 0, r.stderr[-3000:]
    run_dir = only_run(root)
    first_rows = rows(run_dir)
    first = first_rows[-1]
    r = run_cmd([*doomfleet_cmd, "train", "--resume", run_dir, "--run.total_observations", "800",
                 "--workers", "1"], timeout=180)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "resumed" in r.stderr
    second = rows(run_dir)[len(first_rows):]
    resumed = second[-1]
    assert resumed["run/observations"] >= 800
    assert resumed["run/updates"] > first["run/updates"]
    assert resumed["run/weights_version"] > first["run/weights_version"]
    # every row of the resumed learner starts from the saved counters, not from zero
    assert all(x["run/observations"] >= first["run/observations"] for x in second)
    assert all(x["run/episodes"] >= first["run/episodes"] for x in second)


def test_sigint_stops_every_process_after_a_final_checkpoint(tmp_path, base_port, doomfleet_cmd):
    root = str(tmp_path)
    p = subprocess.Popen([*doomfleet_cmd, "train", *SMALL, "--run.run_root", root, "--service.port", str(base_port),
                          "--workers", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wait_until(lambda: the_run_once(root, lambda d: any(r["run/observations"] > 300 for r in rows(d))), 120,
                   "training to get going (300 observations)", every=0.5)
    except BaseException:
        p.kill()
        raise
    below = descendants(p.pid)  # the actor supervisor, its fork server, workers and their game engines
    assert len(below) >= 1 + 1 + 2 + 2, below
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 0, err[-3000:]
    assert "final checkpoint" in err
    wait_until(lambda: not any(alive(c) for c in below), 10, "every process below doomfleet train gone", every=0.2)


def test_doomfleet_train_killed_outright_leaves_no_actor_behind(tmp_path, base_port, doomfleet_cmd):
    """Its actors are in sessions of their own (a Ctrl-C is the learner's to pass on), and would
    wait for a learner that is gone, then join the next run on the port: they die with it."""
    root = str(tmp_path)
    p = subprocess.Popen([*doomfleet_cmd, "train", *SMALL, "--run.run_root", root, "--service.port", str(base_port),
                          "--workers", "1", "--dqn.learning_starts", "1000000"], stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    try:
        wait_until(lambda: the_run_once(root, lambda d: any(r["run/observations"] > 50 for r in rows(d))), 120,
                   "the actor to play (50 observations)", every=0.5)
        below = descendants(p.pid)
        assert len(below) >= 1 + 1 + 1 + 1, below
    finally:
        p.kill()
        p.wait(30)
    wait_until(lambda: not any(alive(c) for c in below), 30, "every process below the killed doomfleet train gone")


def test_actors_carry_on_with_a_learner_killed_and_resumed(tmp_path, base_port):
    root = str(tmp_path)
    addr = ["--service.port", str(base_port)]
    learner = subprocess.Popen([sys.executable, "-m", "learner", *SMALL, *addr, "--run.run_root", root,
                                "--run.total_observations", "1000000", "--run.checkpoint_interval_s", "1"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    health = f"http://127.0.0.1:{base_port + 5}/readyz"
    actor_log = tmp_path / "actors.log"
    with open(actor_log, "w") as out:
        actors = subprocess.Popen([sys.executable, "-m", "actor", "--learner", f"tcp://127.0.0.1:{base_port}",
                                   "--workers", "2", "--health-port", str(base_port + 5)], stdout=out, stderr=out)

    said = {"readyz": ""}  # what /readyz last said, for a failure's message

    def without_the_learner() -> list:
        """How long each worker has heard nothing from its learner, as the supervisor's /readyz says."""
        try:
            body = urllib.request.urlopen(health, timeout=5).read().decode()
        except urllib.error.HTTPError as e:  # 503: not ready (a worker stale, or none heard yet)
            body = e.read().decode()
        except OSError as e:  # not answering (yet)
            said["readyz"] = repr(e)
            return []
        said["readyz"] = body
        return [float(s) for s in re.findall(r"heard from the learner ([\d.]+) s ago", body)]

    def gone_or_2_s_without_the_learner() -> bool:
        if actors.poll() is not None:
            return True  # the check after the wait says so
        quiet = without_the_learner()
        return len(quiet) == 2 and min(quiet) >= 2

    try:
        # both workers joined (one alone can train this far, and a worker the learner never
        # welcomed has nothing to carry on from), a checkpoint written, 20 updates
        run_dir = wait_until(lambda: len(without_the_learner()) == 2 and the_run_once(root, lambda d: os.path.exists(
            os.path.join(d, "checkpoints", "latest.json")) and any(r["run/updates"] > 20 for r in rows(d))), 120,
            lambda: f"both workers joined and training going (a checkpoint, 20 updates); /readyz said last:\n"
                    f"{said['readyz']}", every=0.5)
        learner.kill()  # SIGKILL: no final checkpoint, no goodbye
        learner.wait()
        n_before = len(rows(run_dir))
        with open(os.path.join(run_dir, "checkpoints", "latest.json")) as fh:
            _, ckpt_obs, ckpt_updates, _ = json.load(fh)["file"].split("_")  # ckpt_<obs>_<updates>_<ms>.pt
        # both workers 2 s without word from the learner, by their supervisor's own count (not a
        # sleep of ours): they have had their chance to give up on it
        wait_until(gone_or_2_s_without_the_learner, 60, lambda: "both workers 2 s without the learner, as their "
                   f"supervisor reports; /readyz said last:\n{said['readyz']}\nthe actors' log ends:\n"
                   f"{text_of(actor_log)[-3000:]}", every=0.5)
        assert actors.poll() is None, "actors must outlive the learner"
        resumed = subprocess.run([sys.executable, "-m", "learner", "--resume", run_dir, *addr,
                                  "--run.total_observations", str(rows(run_dir)[-1]["run/observations"] + 600)],
                                 capture_output=True, text=True, timeout=180)
        assert resumed.returncode == 0, resumed.stderr[-3000:]
        actors.wait(timeout=30)
    finally:
        for p in (learner, actors):
            if p.poll() is None:
                p.kill()
    actor_out = text_of(actor_log)
    assert actors.returncode == 0, actor_out[-3000:]
    assert "restarting" not in actor_out  # the same actor processes carried on
    before, after = rows(run_dir)[:n_before], rows(run_dir)[n_before:]
    assert max(r["actors/live"] for r in after) == 2  # both rejoined the new learner
    assert after[0]["run/observations"] > 0 and after[0]["run/updates"] > 0  # counters resumed
    # exactly from the last whole checkpoint (what it trained on after it is lost with the learner)
    assert f"at {int(ckpt_obs)} observations, {int(ckpt_updates)} updates" in resumed.stderr, resumed.stderr[-2000:]
    assert after[0]["run/updates"] >= int(ckpt_updates)
    assert after[-1]["run/updates"] > after[0]["run/updates"]  # and training went on
    # weight versions only grow across the restart, though the checkpoint was older
    assert min(r["run/weights_version"] for r in after) > max(r["run/weights_version"] for r in before)
    # they played on with the seeds the first learner gave them: the second shows none it did not give
    with open(os.path.join(run_dir, "actors.json")) as fh:
        table = json.load(fh)["actors"]
    assert table and all(a["seed"] is None for a in table), table
    # at most the chunks that were in flight when the learner died (send window and queues)
    assert after[-1]["wire/rejected"] <= 2 * 8


def test_a3c_actors_stream_rollouts_and_the_learner_applies_them_then_resumes(tmp_path, base_port, doomfleet_cmd):
    root = str(tmp_path)
    flags = ["--run.algo", "a3c", "--env.scenario", "basic", "--env.max_episode_frames", "0", "--a3c.lstm_size", "64",
             "--run.publish_interval_s", "0.2", "--run.progress_interval_s", "0.5", "--run.run_root", root,
             "--service.port", str(base_port), "--workers", "2"]
    # long enough for several heartbeats (1 s apart) to report the actors' weights versions
    r = run_cmd([*doomfleet_cmd, "train", *flags, "--run.total_observations", "1500"], timeout=180)
    assert r.returncode == 0, r.stderr[-3000:]
    (run_dir,) = glob.glob(os.path.join(root, "basic__a3c__*"))
    first = rows(run_dir)
    last = first[-1]
    assert last["run/observations"] >= 1500 and last["wire/rejected"] == 0
    assert last["run/updates"] >= 1500 // 5  # one update per rollout of 5 steps (fewer steps at episode ends)
    assert "losses/entropy" in last and "losses/value_loss" in last and "entropy" in r.stderr
    assert 0.0 <= last["offpolicy/log_ratio_abs"] <= last["offpolicy/log_ratio_max"]
    assert "offpolicy/lag_p90" in last
    assert any((x["actors/version_min"] or 0) > 1 for x in first if x["actors/live"] == 2)
    r = run_cmd([*doomfleet_cmd, "train", "--resume", run_dir, "--run.total_observations", "1700", "--workers", "2"],
                timeout=180)
    assert r.returncode == 0, r.stderr[-3000:]
    second = rows(run_dir)[len(first):]
    assert second[0]["run/updates"] >= last["run/updates"]  # resumed from the final checkpoint, not restarted
    assert second[-1]["run/observations"] >= 1700


def test_a_worker_killed_outright_is_restarted_and_leaves_no_game_engine_behind(tmp_path, base_port):
    learner = subprocess.Popen([sys.executable, "-m", "learner", *SMALL, "--service.port", str(base_port),
                                "--run.run_root", str(tmp_path), "--run.total_observations", "1000000"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    actors = subprocess.Popen([sys.executable, "-m", "actor", "--learner", f"tcp://127.0.0.1:{base_port}",
                               "--workers", "1", "--health-port", str(base_port + 5)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    metrics_url = f"http://127.0.0.1:{base_port + 5}/metrics"

    try:
        def worker_and_engine():
            workers = actor_workers(actors.pid)
            engine = workers and engines_of(workers[0])
            return (workers[0], engine) if engine else None

        worker, engine = wait_until(worker_and_engine, 60, "the worker's game engine to start")
        os.kill(worker, signal.SIGKILL)
        wait_until(lambda: not os.path.exists(f"/proc/{engine[0]}"), 30, "the dead worker's game engine gone",
                   every=0.2)
        wait_until(lambda: [c for c in actor_workers(actors.pid) if c != worker], 30,
                   "the supervisor to restart the worker")
        # the new process plays other games than the one killed: the learner gave it a seed of its own
        table = os.path.join(only_run(str(tmp_path)), "actors.json")

        def seeds() -> list:
            return [a["seed"] for a in json.load(open(table))["actors"]] if os.path.exists(table) else []

        wait_until(lambda: len(seeds()) == 2, 30, "both workers in the learner's table")
        assert None not in seeds() and seeds()[0] != seeds()[1], seeds()
        # the supervisor's /metrics: the restart counted, the new worker's own counters going,
        # and the names docs/metrics.md lists for `actor/`, no other
        said = {}

        def served() -> dict:
            said["text"] = urllib.request.urlopen(metrics_url, timeout=5).read().decode()
            got = {(s.name, tuple(sorted(s.labels.items()))): s.value
                   for f in text_string_to_metric_families(said["text"]) for s in f.samples}
            return got if got.get(("doomfleet_actor_frames_by_worker_total", (("worker", "0"),)), 0) > 0 else {}

        got = wait_until(served, 30, lambda: f"the new worker's frames on /metrics:\n{said.get('text')}")
        assert got[("doomfleet_actor_worker_restarts_by_worker_total", (("worker", "0"),))] == 1
        assert got[("doomfleet_actor_workers_running", ())] == 1
        assert got[("doomfleet_actor_game_restarts_by_worker_total", (("worker", "0"),))] == 0
        assert 0 <= got[("doomfleet_actor_heard_ago_seconds_by_worker", (("worker", "0"),))] < 10
        families = {f.name for f in text_string_to_metric_families(said["text"]) if f.name.startswith("doomfleet_")}
        assert families == {m.prometheus for m in catalogue().family("actor")}
    finally:
        for p in (actors, learner):
            p.send_signal(signal.SIGTERM)
        for p in (actors, learner):
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_a_learner_told_to_serve_when_done_stays_up_with_its_final_weights(tmp_path, base_port):
    """--run.when_done serve (the manifests' learner): at the budget the actors are told the run
    is over and exit 0, and the learner stays up, ready, its policy service answering with the
    final weights, telling actors that come late to leave, until SIGTERM."""
    from doomfleet_client import PolicyClient

    run_dir, log = str(tmp_path / "job"), tmp_path / "learner.log"
    p = base_port
    with open(log, "w") as fh:
        learner = subprocess.Popen([sys.executable, "-m", "learner", *SMALL, "--run.total_observations", "600",
                                    "--run-dir", run_dir, "--service.port", str(p),
                                    "--service.metrics_port", str(p + 4), "--run.when_done", "serve"],
                                   stdout=fh, stderr=subprocess.STDOUT)
    actor = [sys.executable, "-m", "actor", "--learner", f"tcp://127.0.0.1:{p}", "--workers", "1"]
    staying = "serving its final weights until stopped"
    try:
        r = run_cmd(actor, timeout=180)
        assert r.returncode == 0, r.stderr[-3000:]  # told the run is over
        # past its final checkpoint, the learner says it stays (or exits): the moment it would have left
        wait_until(lambda: staying in log.read_text() or learner.poll() is not None, 60,
                   "the learner to say it stays, or to exit")
        assert learner.poll() is None, "the learner exited after its budget"
        assert urllib.request.urlopen(f"http://127.0.0.1:{p + 4}/readyz", timeout=5).status == 200
        final = rows(run_dir)[-1]
        assert final["run/observations"] >= 600
        # the weights it serves are the final checkpoint's, not the last ones published on the way
        import numpy as np
        import torch

        from common.checkpoint import load_latest
        from common.networks import build_network

        state = load_latest(os.path.join(run_dir, "checkpoints"))
        model = build_network(state["net"])
        model.load_state_dict(state["algo"]["online"])
        obs = np.random.default_rng(0).integers(0, 255, (state["net"]["history"], state["net"]["height"],
                                                          state["net"]["width"]), dtype=np.uint8)
        with torch.no_grad():
            q = model(torch.from_numpy(obs)[None])[0].numpy()
        with PolicyClient(f"tcp://127.0.0.1:{p + 3}") as c:
            assert c.info()["version"] == final["run/weights_version"]
            np.testing.assert_allclose(c.act(obs)["q"], q, rtol=1e-5, atol=1e-6)
        # a late actor is told to leave too; one of a Deployment's (--when-done wait) stays up,
        # not ready, saying why, and exits 0 when stopped (a Deployment restarts what exits)
        late_log = tmp_path / "late.log"
        with open(late_log, "w") as fh:
            late = subprocess.Popen([*actor, "--when-done", "wait", "--health-port", str(p + 5)], stdout=fh,
                                    stderr=subprocess.STDOUT)
        said = {}

        def readyz() -> str:
            try:
                said["body"] = urllib.request.urlopen(f"http://127.0.0.1:{p + 5}/readyz", timeout=5).read().decode()
            except urllib.error.HTTPError as e:
                said["body"] = e.read().decode()
            except OSError as e:
                said["body"] = repr(e)
            return said["body"]

        try:
            wait_until(lambda: "the run is over" in readyz(), 60,
                       lambda: f"the late actor waiting, not ready; /readyz: {said.get('body')}\n{text_of(late_log)}")
            assert late.poll() is None and "over" in text_of(late_log), text_of(late_log)[-3000:]
            assert urllib.request.urlopen(f"http://127.0.0.1:{p + 5}/healthz", timeout=5).status == 200
        finally:
            late.terminate()
            late.wait(30)
        assert late.returncode == 0, text_of(late_log)[-3000:]
    finally:
        stop(learner)
    out = log.read_text()
    assert learner.returncode == 0, out[-3000:]
    assert staying in out
