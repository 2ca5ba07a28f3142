"""`doomfleet study`: trials of a search space over a preset, each an ordinary run, met in a
journal file or PostgreSQL by several workers, killed outright (a worker, then the whole study)
and carried on: no trial counted twice, the best settings written as a preset. The trials are
the random-policy baseline on tiny evaluations (what is under test is the study, not learning),
its score moved by the settings drawn (frame skip, a time limit)."""
import json
import os
import shutil
import signal
import subprocess
import sys
import tomllib

import pytest
from conftest import text_of, wait_until

pytestmark = pytest.mark.slow
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

STUDY = """
[study]
name = "{name}"
preset = "{preset}"
trials = {trials}
objective = "eval/score_mean"
over = "last"
last_epochs = 1
startup_trials = 2

[set]
run.algo = "random"
run.epochs = 2
run.eval_observations = 24

[search]
env.frame_skip = {{int = [1, 8]}}
env.max_episode_frames = {{choices = [10, 30, 0]}}
"""


def study_file(tmp_path, name: str, trials: int) -> str:
    path = tmp_path / f"{name}.toml"
    path.write_text(STUDY.format(name=name, preset=os.path.join(ROOT, "configs", "basic.toml"), trials=trials))
    return str(path)


def started_a_trial(log, proc) -> bool:
    """The worker logged its first trial (a worker that exited instead fails the wait at once)."""
    if proc.poll() is not None:
        pytest.fail(f"the worker exited ({proc.returncode}): {text_of(log)[-2000:]}")
    return "trial " in text_of(log)


def worker(args: list, log) -> subprocess.Popen:
    """A study worker in a session of its own (so its whole tree can be killed at once)."""
    with open(log, "a") as out:
        return subprocess.Popen([sys.executable, "-m", "doomfleet.cli", "study", *args], stdout=out,
                                stderr=subprocess.STDOUT, start_new_session=True,
                                env=dict(os.environ, PYTHONUNBUFFERED="1"))


def trials_of(storage, name: str) -> list:
    import optuna

    return optuna.load_study(study_name=name, storage=storage).get_trials(deepcopy=False)


def finished(trials) -> int:
    return sum(t.state.name in ("COMPLETE", "PRUNED") for t in trials)


def alive(pid) -> bool:
    try:
        os.kill(int(pid), 0)
    except (OSError, TypeError, ValueError):
        return False
    return not text_of(f"/proc/{pid}/stat").split(") ")[-1].startswith("Z")


def kill_tree(p: subprocess.Popen) -> None:
    try:
        os.killpg(p.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    p.wait(30)


def check_no_trial_counted_twice(trials, want: int, workers: int) -> None:
    """Every trial one state; the finished ones `want` (a second worker may have asked for one
    more while the last ran); each failed one (a killed worker's) run again as a trial of its own
    that finished, and no run directory finished twice."""
    done = [t for t in trials if t.state.name in ("COMPLETE", "PRUNED")]
    assert want <= len(done) <= want + workers - 1, [(t.number, t.state.name) for t in trials]
    failed = [t for t in trials if t.state.name == "FAIL"]
    assert failed, "no trial was cut short: the kills came too late to test anything"
    for f in failed:
        again = [t for t in trials if t.user_attrs.get("retry_of") == f.number]
        assert len(again) == 1 and again[0].params == f.params, (f.number, [t.number for t in again])
        assert again[0].state.name in ("COMPLETE", "PRUNED", "FAIL")
    dirs = [t.user_attrs["run_dir"] for t in done]
    assert len(dirs) == len(set(dirs))
    assert not [t.number for t in trials if t.state.name in ("RUNNING", "WAITING")]


def check_outputs(folder, trials) -> None:
    best = tomllib.loads(text_of(os.path.join(folder, "best.toml")))
    top = max((t for t in trials if t.state.name == "COMPLETE"), key=lambda t: t.value)
    assert best["env"]["frame_skip"] == top.params["env.frame_skip"] and best["run"]["algo"] == "random"
    assert best["env"]["scenario"] == "basic"  # the preset's, under the study's draws
    assert f"Best: trial {top.number}, {top.value:.3f}" in text_of(os.path.join(folder, "results.md"))
    for t in trials:  # each trial an ordinary run directory, of the settings it was given
        if t.state.name == "COMPLETE":
            run_dir = t.user_attrs["run_dir"]  # kept from the study's folder: the journal names no machine's paths
            assert not os.path.isabs(run_dir), run_dir
            cfg = json.loads(text_of(os.path.join(folder, run_dir, "config.json")))
            assert cfg["env"]["frame_skip"] == t.params["env.frame_skip"]
            assert cfg["env"]["max_episode_frames"] == t.params["env.max_episode_frames"]


def test_a_journal_study_of_two_workers_survives_a_killed_worker_and_a_killed_study(tmp_path):
    from optuna.storages.journal import JournalFileBackend, JournalStorage

    spec, folder = study_file(tmp_path, "journal", 8), str(tmp_path / "study")
    args = [spec, "--dir", folder]
    first, second = worker(args, tmp_path / "w1.log"), worker(args, tmp_path / "w2.log")
    procs = [first, second]
    try:
        wait_until(lambda: started_a_trial(tmp_path / "w1.log", first), 120, "the first worker's first trial")
        os.kill(first.pid, signal.SIGKILL)  # the worker alone: its trial's run is told to stop (it dies with it)
        first.wait(30)
        storage = JournalStorage(JournalFileBackend(os.path.join(folder, "journal.log")))
        orphan = [t.user_attrs.get("pid") for t in trials_of(storage, "journal")
                  if t.state.name == "RUNNING" and t.user_attrs.get("worker", "").endswith(f":{first.pid}")]
        wait_until(lambda: not any(alive(p) for p in orphan), 60, "the killed worker's run to stop")
        procs.append(worker(args, tmp_path / "w1.log"))  # started again: it reclaims the trial cut short
        wait_until(lambda: finished(trials_of(storage, "journal")) >= 4, 300, "half the trials")
        for p in procs:  # the whole study, every worker and run, killed outright
            kill_tree(p)
        again = worker(args, tmp_path / "w3.log")
        procs.append(again)
        assert again.wait(300) == 0, text_of(tmp_path / "w3.log")[-3000:]
    finally:
        for p in procs:
            kill_tree(p)
    trials = trials_of(storage, "journal")
    check_no_trial_counted_twice(trials, 8, 2)
    # the preset itself is trial 0, once, though two workers started the study together
    assert [t.number for t in trials if t.user_attrs.get("the_preset")] == [0], [(t.number, t.state.name, t.user_attrs) for t in trials][:3]
    assert trials[0].params == {"env.frame_skip": 4, "env.max_episode_frames": 0}
    check_outputs(folder, trials)
    assert "is gone; marked failed, its settings queued again" in text_of(tmp_path / "w1.log") + text_of(tmp_path / "w3.log")
    shown = subprocess.run([sys.executable, "-m", "doomfleet.cli", "study", "--show", folder], capture_output=True,
                           text=True, timeout=60)
    assert shown.returncode == 0 and shown.stdout == text_of(os.path.join(folder, "results.md")), shown.stderr
    # carried on with more trials, the same study; with another search, refused
    more = text_of(spec).replace("trials = 8", "trials = 9")
    with open(spec, "w") as fh:
        fh.write(more)
    again = subprocess.run([sys.executable, "-m", "doomfleet.cli", "study", *args], capture_output=True, text=True,
                           timeout=180)
    assert again.returncode == 0 and finished(trials_of(storage, "journal")) >= 9, again.stderr[-2000:]
    with open(spec, "w") as fh:
        fh.write(more.replace("{int = [1, 8]}", "{int = [2, 8]}"))
    other = subprocess.run([sys.executable, "-m", "doomfleet.cli", "study", *args], capture_output=True, text=True,
                           timeout=60)
    assert other.returncode == 2 and "only [study] trials may change" in other.stderr


def postgres(tmp_path, port: int):
    """A PostgreSQL cluster of this test's own (Debian's package), on loopback; (stop, URL)."""
    import glob

    bins = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"))
    if not bins:
        why = "PostgreSQL is not installed (Debian's postgresql package; .ci/run installs it)"
        pytest.fail(why) if os.environ.get("CI") else pytest.skip(why)
    bindir, data = os.path.dirname(bins[-1]), tmp_path / "pg"
    as_user = [] if os.getuid() != 0 else ["runuser", "-u", "postgres", "--"]  # it never runs as root
    data.mkdir()
    if as_user:
        shutil.chown(data, "postgres")
        os.chmod(tmp_path, 0o755)
        for parent in tmp_path.parents:  # the way to its data, readable by postgres
            if str(parent) in ("/", "/tmp"):
                break
            os.chmod(parent, os.stat(parent).st_mode | 0o005)
    run = lambda *cmd: subprocess.run([*as_user, *cmd], capture_output=True, text=True, timeout=120)  # noqa: E731
    r = run(f"{bindir}/initdb", "-D", str(data), "-A", "trust", "-U", "doomfleet")
    assert r.returncode == 0, r.stderr
    r = run(f"{bindir}/pg_ctl", "-D", str(data), "-l", str(data / "log"), "-w", "-o",
            f"-p {port} -k {data} -c listen_addresses=127.0.0.1", "start")
    assert r.returncode == 0, r.stderr + text_of(data / "log")
    r = run(f"{bindir}/createdb", "-h", "127.0.0.1", "-p", str(port), "-U", "doomfleet", "studies")
    assert r.returncode == 0, r.stderr
    return (lambda: run(f"{bindir}/pg_ctl", "-D", str(data), "-m", "immediate", "stop")), \
        f"postgresql://doomfleet@127.0.0.1:{port}/studies"


def test_two_workers_on_postgresql_one_killed_share_the_trials(tmp_path, base_port):
    stop, url = postgres(tmp_path, base_port)
    try:
        spec = study_file(tmp_path, "pg", 4)
        first = worker([spec, "--storage", url, "--dir", str(tmp_path / "a")], tmp_path / "a.log")
        wait_until(lambda: started_a_trial(tmp_path / "a.log", first), 120, "the first worker's first trial")
        # another worker, on its own folder (as on another machine): the study file from the database
        # (its URL from a file, as a Kubernetes Secret gives it: deploy/k8s/study)
        (tmp_path / "url").write_text(url + "\n")
        second = worker(["--join", "pg", "--storage-file", str(tmp_path / "url"), "--dir", str(tmp_path / "b")],
                        tmp_path / "b.log")
        procs = [first, second]
        try:
            wait_until(lambda: started_a_trial(tmp_path / "b.log", second), 120, "the joined worker's first trial")
            kill_tree(first)
            procs.append(worker([spec, "--storage", url, "--dir", str(tmp_path / "a")], tmp_path / "a.log"))
            for p in procs[1:]:
                assert p.wait(300) == 0
        finally:
            for p in procs:
                kill_tree(p)
        trials = trials_of(url, "pg")
        check_no_trial_counted_twice(trials, 4, 2)
        assert {t.user_attrs["worker"].rpartition(":")[2] for t in trials} >= {str(first.pid), str(second.pid)}
        shown = subprocess.run([sys.executable, "-m", "doomfleet.cli", "study", "--show", "pg", "--storage", url],
                               capture_output=True, text=True, timeout=60)
        assert shown.returncode == 0 and "Study `pg`: " in shown.stdout, shown.stderr
    finally:
        stop()


def test_a_worker_whose_trials_all_fail_stops_and_says_where_to_look(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text(STUDY.format(name="broken", preset=os.path.join(ROOT, "configs", "basic.toml"), trials=8)
                    .replace('run.algo = "random"', 'run.algo = "random"\nenv.scenario = "no_such_scenario"'))
    r = subprocess.run([sys.executable, "-m", "doomfleet.cli", "study", str(path)], capture_output=True, text=True,
                       timeout=180)
    assert r.returncode == 1, r.stderr[-2000:]
    assert "3 trials' runs failed in a row" in r.stderr and "broken/trials/0002.log" in r.stderr
    assert "no_such_scenario" in text_of(tmp_path / "broken" / "trials" / "0002.log")
