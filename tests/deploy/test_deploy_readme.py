"""deploy/README.md's Kubernetes section followed from a fresh clone, as far as a machine without
a cluster can: its commands run as written, with `--dry-run=client` (or `kubectl kustomize`,
`kubectl patch --local`) where they would reach an API server; the Secrets they make are then
mounted as the kubelet would (a folder of files, one per key), and the learner and an actor run
here with the dev overlay's own arguments and mounts (loopback instead of the Service's name).
The actor joins, a client gets in with its key, a client added the README's way gets in after
the learner's restart, which finds its run over and serves it (--run.when_done serve)."""
import base64
import os
import re
import shlex
import subprocess
import sys

import pytest
import yaml
from conftest import wait_until
from procs import metrics_rows, stop
from test_manifests import args_of, of_kind, tool

from doomfleet_client import PolicyClient

pytestmark = pytest.mark.slow

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))


def section(readme: str, title: str) -> str:
    return readme.split(f"## {title}\n", 1)[1].split("\n## ", 1)[0]


def commands(text: str) -> list:
    """The shell commands of a text, in order: its code blocks' lines (continued lines joined)
    and what it quotes inline, where they start with doomfleet or kubectl."""
    text = re.sub(r"\\\n\s*", "", text)  # a code block's continued lines
    found = re.finditer(r"^ {4,}((?:kubectl|doomfleet) [^\n]*)$|`((?:kubectl|doomfleet) [^`]+)`", text, re.M)
    return [" ".join((m[1] or m[2]).split()) for m in found]


def offline(cmd: str) -> list | None:
    """The command as run here: doomfleet from this Python; kubectl without a cluster (None: it
    only reads a cluster's state)."""
    if cmd.startswith("doomfleet "):
        return [sys.executable, "-m", "doomfleet.cli", *shlex.split(cmd)[1:]]
    if " | kubectl apply -f -" in cmd:
        cmd = cmd.split(" | ")[0]
    words = shlex.split(cmd)
    if words[1:3] == ["apply", "-k"]:
        return ["kubectl", "kustomize", words[3]]
    if "create" in words:
        return words + ([] if "--dry-run=client" in words else ["--dry-run=client", "-o", "yaml"])
    return None  # get, logs, rollout, patch, delete: a cluster's


def mount(secret: dict, folder: str) -> str:
    """A Secret as the kubelet mounts it whole: a file per key, readable by the pod's group."""
    os.makedirs(folder)
    for key, value in secret["data"].items():
        path = os.path.join(folder, key)
        with open(path, "wb") as fh:
            fh.write(base64.b64decode(value))
        os.chmod(path, 0o440)
    return folder


def test_the_kubernetes_section_as_written_from_a_fresh_clone(tmp_path, base_port):
    clone = str(tmp_path / "clone")
    subprocess.run(["git", "clone", "-q", ROOT, clone], check=True, timeout=120)
    readme = open(os.path.join(clone, "deploy", "README.md")).read()
    kubernetes = section(readme, "Kubernetes")
    steps = commands(kubernetes)
    kubectl = tool("kubectl")
    secrets, built = {}, None

    def run_step(cmd: str):
        nonlocal built
        argv = offline(cmd)
        if argv is None:
            return
        argv = [kubectl, *argv[1:]] if argv[0] == "kubectl" else argv
        r = subprocess.run(argv, cwd=clone, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, f"{cmd}: {r.stdout[-2000:]}{r.stderr[-2000:]}"
        docs = [d for d in yaml.safe_load_all(r.stdout) if isinstance(d, dict)] if "yaml" in argv or "kustomize" in argv else []
        for d in docs:
            if d.get("kind") == "Secret":
                secrets[d["metadata"]["name"]] = d
        if "kustomize" in argv:
            built = docs

    first_apply = next(i for i, c in enumerate(steps) if " apply -k " in c)
    for cmd in steps[:first_apply]:  # the image aside (test_image.py builds it): keys, Secrets
        run_step(cmd)
    assert {"doomfleet-learner-keys", "doomfleet-authorized-keys", "doomfleet-actor-keys"} <= set(secrets)
    run_step("kubectl apply -k deploy/k8s/overlays/dev")  # the step's other overlay: the one to try a cluster with
    assert of_kind(built, "Namespace", "doomfleet-dev")

    # The pods' volumes, here: each Secret mounted whole, the run volume and ViZDoom's folder.
    (learner,) = of_kind(built, "StatefulSet", "doomfleet-learner")["spec"]["template"]["spec"]["containers"]
    (actor,) = of_kind(built, "Job", "doomfleet-actor")["spec"]["template"]["spec"]["containers"]
    mounted = {}

    def local_paths(container: dict, pod: dict) -> dict:
        volumes = {v["name"]: v for v in pod["volumes"]}
        paths = {}
        for m in container["volumeMounts"]:
            v = volumes.get(m["name"], {})  # (the run's volume is the StatefulSet's claim)
            if "secret" in v:
                name = v["secret"]["secretName"]
                mounted.setdefault(name, mount(secrets[name], str(tmp_path / "secrets" / f"{name}-{len(mounted)}")))
                paths[m["mountPath"]] = mounted[name]
            elif m["mountPath"] == "/runs":
                paths["/runs"] = str(tmp_path / "runs")
        return paths

    def here(args: list, paths: dict) -> list:
        out = []
        for a in args:
            for inside, outside in sorted(paths.items(), key=lambda kv: -len(kv[0])):
                a = a.replace(inside, outside)
            out.append(a.replace("/opt/doomfleet", clone))
        return out

    lpaths = local_paths(learner, of_kind(built, "StatefulSet", "doomfleet-learner")["spec"]["template"]["spec"])
    apaths = local_paths(actor, of_kind(built, "Job", "doomfleet-actor")["spec"]["template"]["spec"])
    largs = here(args_of(learner), lpaths)
    assert largs[0] == "learner" and "--run.when_done=serve" in largs
    largs = [a.replace("--service.host=0.0.0.0", "--service.host=127.0.0.1")
             .replace("--service.metrics_port=9100", f"--service.metrics_port={base_port + 4}") for a in largs]
    largs += [f"--service.port={base_port}", "--run.total_observations=300", "--dqn.learning_starts=100",
              "--run.evaluate=false", "--run.progress_interval_s=0.5"]
    aargs = here(args_of(actor), apaths)
    assert aargs[0] == "actor"
    aargs = [a.replace("tcp://doomfleet-learner:5555", f"tcp://127.0.0.1:{base_port}") for a in aargs]
    learner_cmd = [sys.executable, "-m", "doomfleet.cli", *largs]
    run_dir = os.path.join(tmp_path, "runs", "main")

    logs = [tmp_path / "learner1.log", tmp_path / "learner2.log"]

    def start(log):
        with open(log, "w") as fh:
            return subprocess.Popen(learner_cmd, cwd=str(tmp_path), stdout=fh, stderr=subprocess.STDOUT)

    proc = start(logs[0])
    try:
        actor_run = subprocess.run([sys.executable, "-m", "doomfleet.cli", *aargs], cwd=str(tmp_path),
                                   capture_output=True, text=True, timeout=240)
        assert actor_run.returncode == 0, actor_run.stderr[-3000:]  # joined, played, told the run is over
        assert "joined run" in actor_run.stderr
        assert metrics_rows(run_dir)[-1]["run/observations"] >= 300
        with PolicyClient(f"tcp://127.0.0.1:{base_port + 3}", keys=os.path.join(clone, "keys", "client1")) as c:
            assert c.info()["algo"] == "dqn"

        # "Adding a client", as written: a pair for the same learner key, the authorized Secret
        # made again, the learner restarted (the rollout: a new pod, the same volume)
        added = commands(kubernetes.split("**Adding a client.**", 1)[1].split("**Rotating keys.**", 1)[0])
        assert any(c.startswith("doomfleet keys keys --add-clients") for c in added), added
        for cmd in added:
            run_step(cmd)
        assert "client2.key" in secrets["doomfleet-authorized-keys"]["data"]
        stop(proc)
        os.rename(mounted["doomfleet-authorized-keys"], str(tmp_path / "old-authorized"))
        mount(secrets["doomfleet-authorized-keys"], mounted["doomfleet-authorized-keys"])
        proc = start(logs[1])
        addr = f"tcp://127.0.0.1:{base_port + 3}"

        def client2_gets_in():
            try:
                with PolicyClient(addr, timeout_s=1, retries=0, keys=os.path.join(clone, "keys", "client2")) as c:
                    return c.info()["algo"] == "dqn"
            except Exception:  # not up yet
                return False

        wait_until(client2_gets_in, 90, "client2 to get in after the learner's restart")
        assert proc.poll() is None  # a run that is over: served, not restarted
    finally:
        stop(proc)
    out = logs[1].read_text()
    assert proc.returncode == 0, out[-3000:]
    assert "is over (" in out and "serving its final weights" in out, out[-3000:]

    # the README's way to change the number of actors, on the built Job (kubectl patch --local)
    patch = next(c for c in steps if " patch job doomfleet-actor " in c)
    job = tmp_path / "job.yaml"
    job.write_text(yaml.safe_dump(of_kind(built, "Job", "doomfleet-actor")))
    words = shlex.split(patch)
    p = words[words.index("-p") + 1]
    r = subprocess.run([kubectl, "patch", "--local", "-f", str(job), "--type", "merge", "-p", p, "-o", "yaml"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert yaml.safe_load(r.stdout)["spec"]["parallelism"] == 64
