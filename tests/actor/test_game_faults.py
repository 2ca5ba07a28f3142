"""ViZDoom itself failing inside an actor: an engine that crashes (SIGKILL) or hangs (SIGSTOP)
is replaced by a new game, and the actor carries on streaming experience."""
import glob
import os
import signal
import subprocess
import sys

import pytest
from conftest import wait_until
from procs import metrics_rows, stop

pytestmark = pytest.mark.slow


def descendants(pid):
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        for task in os.listdir(f"/proc/{p}/task") if os.path.isdir(f"/proc/{p}/task") else []:
            try:
                kids = [int(k) for k in open(f"/proc/{p}/task/{task}/children").read().split()]
            except OSError:
                continue
            out += kids
            todo += kids
    return out


def engines_of(actor_pid):
    out = []
    for pid in descendants(actor_pid):
        try:
            if b"vizdoom -iwad" in open(f"/proc/{pid}/cmdline", "rb").read().replace(b"\0", b" "):
                out.append(pid)
        except OSError:
            pass
    return out


def engine_of(actor_pid):
    return (engines_of(actor_pid) or [None])[0]


def running(pid):
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except OSError:
        return False


def last_row(root):
    runs = glob.glob(os.path.join(root, "basic__dqn__*"))
    return (metrics_rows(runs[0]) or [{}])[-1] if runs else {}



@pytest.mark.parametrize("games", [1, 2])  # with 2, the actor's other game plays on meanwhile
def test_a_crashed_or_hung_game_is_restarted_and_the_actor_carries_on(tmp_path, base_port, games):
    root = str(tmp_path)
    learner = subprocess.Popen([sys.executable, "-m", "learner", "--env.scenario", "basic", "--env.frame_skip", "4",
                                "--env.max_episode_frames", "0", "--dqn.learning_starts", "1000000",
                                "--run.game_timeout_s", "2", "--run.progress_interval_s", "0.3",
                                "--run.games_per_actor", str(games),
                                "--run.run_root", root, "--service.port", str(base_port)],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    log_path = tmp_path / "actor.log"
    actor = subprocess.Popen([sys.executable, "-m", "actor", "--learner", f"tcp://127.0.0.1:{base_port}",
                              "--workers", "1", "--log-level", "DEBUG"], stdout=subprocess.DEVNULL,
                             stderr=open(log_path, "w"))
    try:
        wait_until(lambda: last_row(root).get("run/observations", 0) > 50, 90, "experience")
        engine = engine_of(actor.pid)
        assert engine
        os.kill(engine, signal.SIGKILL)  # the game crashes
        # ViZDoom usually raises once the engine is gone, and the actor starts a new game; when it
        # stays blocked, the watchdog ends the process and the supervisor starts another
        def recoveries():
            log = log_path.read_text()
            return log.count("starting a new one") + log.count("restarting this actor process")

        wait_until(lambda: recoveries() >= 1, 30, "a restarted game")
        crashed_at = last_row(root)["run/observations"]
        wait_until(lambda: last_row(root)["run/observations"] > crashed_at + 50, 30, "experience after the crash")
        wait_until(lambda: len(engines_of(actor.pid)) == games, 30, "every game's engine")
        hung, *others = engines_of(actor.pid)
        assert hung != engine
        os.kill(hung, signal.SIGSTOP)  # the game hangs: the actor's watchdog (2 s) kills it
        wait_until(lambda: recoveries() >= 2, 30, "the hung game replaced")
        wedged = "restarting this actor process" in log_path.read_text()  # ViZDoom stayed blocked: a new process
        if not wedged:
            assert all(running(e) for e in others)  # the watchdog killed the hung game's engine only
        hung_at = last_row(root)["run/observations"]
        # every game steps in each turn of the actor's loop: with 50 observations more, each of the
        # others has stepped since the replacement, and one that failed too would have been replaced
        wait_until(lambda: last_row(root)["run/observations"] > hung_at + 50, 30, "experience after the hang")
        wedged = wedged or "restarting this actor process" in log_path.read_text()
        if not wedged:
            assert recoveries() == 2  # and only that game was replaced: the others played on
            assert last_row(root)["actors/live"] == 1  # the same actor process throughout
            assert last_row(root)["actors/game_restarts"] >= 2  # and the learner shows its game restarts
        assert last_row(root)["wire/rejected"] == 0
    finally:
        stop(learner, actor)
        err = log_path.read_text()
        print(err[-6000:])  # shown when the test fails
    assert err.count("starting a new one") + err.count("restarting this actor process") >= 2, err[-3000:]
    assert "has not returned from a step" in err
    if wedged:
        pytest.skip("ViZDoom stayed blocked after a killed engine, so the watchdog restarted the whole actor "
                    "process: the checks that only the failed game was replaced, in the same process, did not "
                    "run (the rest did); it happens now and then, a rerun usually exercises them")


def test_a_call_still_blocked_after_the_kill_ends_the_actor_process():
    """The watchdog's second stage, on a call that never returns (no engine to kill here)."""
    import threading
    import time

    from actor.gameguard import Watchdog

    wedged = threading.Event()
    wd = Watchdog(0.3, on_wedged=wedged.set, grace_s=1.0)
    try:
        with wd:
            assert wedged.wait(10), "a call blocked after the kill must end the process"
        assert wd.killed == 1
        wedged.clear()
        with wd:  # a call that returns in time (the sleep is the call): nothing happens
            time.sleep(0.1)
        # The watchdog does nothing visible on a turn where nothing is due, so this lets the timeout
        # under test elapse: past the call's timeout (0.3 s) and the grace after a kill (1 s), the
        # times by which a kill, and then the end of the process, would have come.
        time.sleep(2)
        assert not wedged.is_set() and wd.killed == 1
    finally:
        wd.close()
