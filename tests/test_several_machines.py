"""Several machines, for real: the learner, two actor hosts and a policy client, each in a
network namespace of its own joined by a bridge, started with the very lines of the README's
"Several machines" section (CURVE keys from `doomfleet keys`). A host without keys gets
nothing."""
import glob
import os
import re
import shlex
import subprocess
import sys
import uuid

import pytest
from conftest import wait_until
from procs import metrics_rows, stop

pytestmark = pytest.mark.slow

ROOT = os.path.join(os.path.dirname(__file__), "..")
SUBNET = "10.214.0"
HOSTS = {"learner": 1, "actor1": 2, "actor2": 3, "client": 4, "stranger": 5}
LEARNER_IP = f"{SUBNET}.{HOSTS['learner']}"
# the learner's line plus what keeps this test short
SMALL = ["--env.scenario", "basic", "--env.frame_skip", "4", "--env.max_episode_frames", "0",
         "--dqn.learning_starts", "300", "--dqn.replay_ratio", "0", "--run.progress_interval_s", "0.5"]


def sh(*cmd):
    subprocess.run(cmd, check=True, capture_output=True, timeout=30)


def readme_lines() -> dict:
    """The README's "Several machines" commands, by what they start."""
    text = open(os.path.join(ROOT, "README.md")).read()
    block = re.search(r"## Several machines\n\n```bash\n(.*?)```", text, re.S).group(1)
    lines = [ln.split("  #")[0].strip() for ln in block.splitlines() if ln.strip() and not ln.startswith("#")]
    out = {}
    for ln in lines:
        words = shlex.split(ln)
        out[words[1] if words[0] == "doomfleet" else "client"] = words
    assert set(out) == {"keys", "learner", "actor", "client"}, out
    return out


@pytest.fixture
def hosts():
    """One namespace per host, each with a veth into one bridge: {name: namespace}."""
    if os.geteuid() != 0:
        pytest.skip("not root: the test makes network namespaces, veth pairs and a bridge (`ip`, iproute2), "
                    "which needs root; run it as root")
    tag = uuid.uuid4().hex[:5]
    bridge, made = f"dfb{tag}", {}
    sh("ip", "link", "add", bridge, "type", "bridge")
    try:
        sh("ip", "link", "set", bridge, "up")
        for name, n in HOSTS.items():
            ns, outer, inner = f"df{tag}{n}", f"dfo{tag}{n}", f"dfi{tag}{n}"
            sh("ip", "netns", "add", ns)
            made[name] = ns
            sh("ip", "link", "add", outer, "type", "veth", "peer", "name", inner)
            sh("ip", "link", "set", inner, "netns", ns)
            sh("ip", "link", "set", outer, "master", bridge)
            sh("ip", "link", "set", outer, "up")
            sh("ip", "netns", "exec", ns, "ip", "addr", "add", f"{SUBNET}.{n}/24", "dev", inner)
            sh("ip", "netns", "exec", ns, "ip", "link", "set", inner, "up")
            sh("ip", "netns", "exec", ns, "ip", "link", "set", "lo", "up")
        yield made
    finally:
        for ns in made.values():
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
        subprocess.run(["ip", "link", "del", bridge], capture_output=True)


def on(ns: str, words: list) -> list:
    """A README line run on a host: `doomfleet` from this Python's environment."""
    exe = os.path.join(os.path.dirname(sys.executable), "doomfleet")
    words = [exe if w == "doomfleet" else sys.executable if w == "python" else w for w in words]
    return ["ip", "netns", "exec", ns, *words]


def test_learner_two_actor_hosts_and_a_client_on_separate_hosts_with_keys(tmp_path, hosts):
    lines = readme_lines()
    keys = str(tmp_path / "keys")

    def here(words):  # the README's relative key folder, and its placeholders, for this test
        return [w.replace("keys/", keys + "/").replace("LEARNER_HOST", LEARNER_IP) for w in words]

    k = lines["keys"]
    subprocess.run(on(hosts["learner"], here([*k[:2], keys, *k[3:]])), check=True, capture_output=True,
                   timeout=60)
    root = str(tmp_path / "runs")
    learner = subprocess.Popen(on(hosts["learner"], here(lines["learner"]) + SMALL + ["--run.run_root", root]),
                               stdout=open(tmp_path / "learner.log", "w"), stderr=subprocess.STDOUT)
    actor_line = here(lines["actor"])
    actor_line[actor_line.index("--workers") + 1] = "1"
    actors = []
    for i, host in enumerate(("actor1", "actor2"), 1):
        line = [w.replace("/actor1", f"/actor{i}") for w in actor_line]
        actors.append(subprocess.Popen(on(hosts[host], line), stdout=open(tmp_path / f"{host}.log", "w"),
                                       stderr=subprocess.STDOUT))
    # a host without keys: no handshake, so no welcome
    stranger = subprocess.Popen(on(hosts["stranger"], [w for w in actor_line if w not in ("--keys", keys + "/actor1")]),
                                stdout=open(tmp_path / "stranger.log", "w"), stderr=subprocess.STDOUT)
    try:
        def row():
            assert learner.poll() is None, open(tmp_path / "learner.log").read()[-3000:]
            runs = glob.glob(os.path.join(root, "*"))
            rows = metrics_rows(runs[0]) if runs else []
            return rows[-1] if rows else {}

        wait_until(lambda: row().get("actors/live") == 2 and row().get("run/updates", 0) > 0, 180,
                   "both actor hosts streaming and the learner training")
        client = subprocess.run(on(hosts["client"], here(lines["client"])), capture_output=True, text=True,
                                timeout=60)
        assert client.returncode == 0, client.stderr[-2000:]
        assert "'algo': 'dqn'" in client.stdout and "'action_names'" in client.stdout
        assert row()["actors/live"] == 2  # the stranger never joined
        assert "joined" not in open(tmp_path / "stranger.log").read()
    finally:
        stop(stranger, *actors, learner)
    log = open(tmp_path / "learner.log").read()
    assert log.count("joined from") == 2, log[-3000:]
