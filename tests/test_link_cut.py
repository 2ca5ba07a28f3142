"""A link cut between an actor host and the learner (network namespaces): the link goes down
for 10 s and up again. The actor neither crashes nor piles up memory, the learner sees it go
silent and come back, and experience flows again."""
import glob
import os
import subprocess
import sys
import time
import uuid

import pytest
from conftest import wait_until
from procs import actor_workers, engines_of, memory_kb, metrics_rows, stop

pytestmark = pytest.mark.slow

LEARNER_IP, ACTOR_IP = "10.213.0.1", "10.213.0.2"


def sh(*cmd):
    subprocess.run(cmd, check=True, capture_output=True, timeout=30)


@pytest.fixture
def actor_host():
    """A network namespace joined to this host by a veth pair: (namespace, host-side link)."""
    if os.geteuid() != 0:
        pytest.skip("not root: the test makes a network namespace and a veth pair (`ip`, iproute2), which "
                    "needs root; run it as root")
    tag = uuid.uuid4().hex[:6]
    ns, host_if, ns_if = f"dfl{tag}", f"dfh{tag}", f"dfn{tag}"
    sh("ip", "netns", "add", ns)
    try:
        sh("ip", "link", "add", host_if, "type", "veth", "peer", "name", ns_if)
        sh("ip", "link", "set", ns_if, "netns", ns)
        sh("ip", "addr", "add", f"{LEARNER_IP}/30", "dev", host_if)
        sh("ip", "link", "set", host_if, "up")
        sh("ip", "netns", "exec", ns, "ip", "addr", "add", f"{ACTOR_IP}/30", "dev", ns_if)
        sh("ip", "netns", "exec", ns, "ip", "link", "set", ns_if, "up")
        sh("ip", "netns", "exec", ns, "ip", "link", "set", "lo", "up")
        yield ns, host_if
    finally:
        subprocess.run(["ip", "link", "del", host_if], capture_output=True)
        subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def rows(root):
    runs = glob.glob(os.path.join(root, "basic__dqn__*"))
    return metrics_rows(runs[0]) if runs else []


def settled(after_cut, n=3):
    """The observations the learner counted, once n metrics rows written since the cut (0.5 s
    apart) show the same count: what was queued before the cut has been read. None before."""
    counts = [r["run/observations"] for r in after_cut[-n:]]
    return counts[0] if len(counts) == n and len(set(counts)) == 1 else None


def worker_pids(pid):
    """The actor's worker processes that run a game engine."""
    return [p for p in actor_workers(pid) if engines_of(p)]


def test_actors_survive_a_10_s_link_cut_and_resume_sending(tmp_path, base_port, actor_host):
    ns, link = actor_host
    root = str(tmp_path)
    learner = subprocess.Popen([sys.executable, "-m", "learner", "--env.scenario", "basic", "--env.frame_skip", "4",
                                "--env.max_episode_frames", "0", "--dqn.learning_starts", "1000000",
                                "--service.host", LEARNER_IP, "--service.insecure", "true",
                                "--service.actor_timeout_s", "3", "--run.progress_interval_s", "0.5",
                                "--run.run_root", root, "--service.port", str(base_port)],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    actor = subprocess.Popen(["ip", "netns", "exec", ns, sys.executable, "-m", "actor", "--learner",
                              f"tcp://{LEARNER_IP}:{base_port}", "--workers", "1"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        wait_until(lambda: rows(root) and rows(root)[-1]["run/observations"] > 100, 90, "experience over the link")
        (worker,) = worker_pids(actor.pid)
        rss_before = memory_kb(worker)["rss"]
        sh("ip", "link", "set", link, "down")
        down_at, written = time.monotonic(), len(rows(root))
        cut_at = wait_until(lambda: settled(rows(root)[written:]), 30, "the learner to read what was already queued")
        wait_until(lambda: rows(root)[-1]["actors/live"] == 0, 20, "the learner to see the actor go silent")
        # the rest of the 10 s the link stays down is the fault under test, not a wait for anything
        time.sleep(max(0.0, down_at + 10 - time.monotonic()))
        during = rows(root)[-1]
        assert during["run/observations"] == cut_at  # nothing gets through a cut link
        assert during["actors/live"] == 0  # the learner saw the actor go silent
        assert actor.poll() is None and worker in worker_pids(actor.pid)  # the same worker, alive
        assert memory_kb(worker)["rss"] < rss_before + 50_000  # under 50 MB more: nothing piled up
        sh("ip", "link", "set", link, "up")
        wait_until(lambda: rows(root)[-1]["run/observations"] > cut_at + 200, 60, "experience after the link came back")
        assert rows(root)[-1]["actors/live"] == 1
        assert worker in worker_pids(actor.pid)
    finally:
        stop(learner, actor)
