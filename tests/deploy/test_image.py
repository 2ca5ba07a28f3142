"""The image built and run: podman builds deploy/Dockerfile on a base made from Debian's
packages (mmdebstrap, then `podman import`: no registry is reachable here), then a learner
container and two actor containers train `basic`, the learner container is killed, and a new
one resumes the run from its volume while the actors rejoin.

Containers use the host network on loopback only. What this machine's pip needs (its wheels
folder, its CA certificate) goes into the build context at build time, never into the
checkout. Podman's storage and settings are this test's own (CONTAINERS_STORAGE_CONF,
CONTAINERS_CONF), under a cache folder that later runs on the machine reuse (layers, base).
"""
import glob
import json
import os
import shutil
import subprocess
import sys

import pytest
import yaml
from conftest import wait_until
from procs import metrics_rows

# one process builds the image and runs its containers (names and a tag of their own): under
# pytest-xdist the module's tests stay together
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("image")]

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..")
CACHE = os.environ.get("DOOMFLEET_PODMAN_CACHE", "/var/tmp/doomfleet-podman")
BASE, IMAGE = "localhost/doomfleet-base:bookworm", "localhost/doomfleet:test"
NAMES = ("dfl-test-learner", "dfl-test-actor1", "dfl-test-actor2")


@pytest.fixture(scope="module")
def podman():
    missing = [t for t in ("podman", "mmdebstrap", "runc") if shutil.which(t) is None]
    if missing:
        if os.environ.get("CI"):
            pytest.fail(f"not installed: {', '.join(missing)} (.ci/run installs them from Debian's packages)")
        pytest.skip(f"not installed: {', '.join(missing)} (Debian's packages of those names; .ci/run installs "
                    "them when run as root)")
    os.makedirs(CACHE, exist_ok=True)
    storage, conf = os.path.join(CACHE, "storage.conf"), os.path.join(CACHE, "containers.conf")
    with open(storage, "w") as fh:
        fh.write(f'[storage]\ndriver = "overlay"\ngraphroot = "{CACHE}/storage"\nrunroot = "{CACHE}/run"\n')
    with open(conf, "w") as fh:  # what podman needs inside this sandbox
        fh.write('[containers]\nnetns = "host"\ndefault_ulimits = ["nofile=20000:20000", "nproc=32768:32768"]\n'
                 f'[engine]\nruntime = "runc"\ncgroup_manager = "cgroupfs"\nevents_logger = "file"\n'
                 f'events_logfile_path = "{CACHE}/events.log"\n')
    env = dict(os.environ, CONTAINERS_STORAGE_CONF=storage, CONTAINERS_CONF=conf)

    def pm(*args, timeout=900, check=True):
        r = subprocess.run(["podman", *args], env=env, capture_output=True, text=True, timeout=timeout)
        if check:
            assert r.returncode == 0, f"podman {' '.join(args[:3])}: {r.stdout[-2000:]}{r.stderr[-3000:]}"
        return r

    for name in NAMES:
        pm("rm", "-f", name, check=False)
    return pm


def pip_setting(name: str) -> str:
    """This machine's pip setting `name` (cert, find-links): its PIP_* variable, else pip's config."""
    if os.environ.get(f"PIP_{name.upper().replace('-', '_')}"):
        return os.environ[f"PIP_{name.upper().replace('-', '_')}"]
    r = subprocess.run([sys.executable, "-m", "pip", "config", "get", f"global.{name}"], capture_output=True, text=True)
    return r.stdout.strip() if r.returncode == 0 else ""


def context(tmp_path) -> str:
    """The build context: the project's tracked files, and this machine's wheels and CA."""
    ctx = tmp_path / "context"
    files = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    for f in files:
        if os.path.isfile(os.path.join(ROOT, f)):
            os.makedirs(ctx / os.path.dirname(f), exist_ok=True)
            shutil.copy2(os.path.join(ROOT, f), ctx / f)
    wheels = ctx / "deploy" / "wheels"
    os.makedirs(wheels, exist_ok=True)
    for folder in pip_setting("find-links").split():
        for whl in glob.glob(os.path.join(folder, "torch-*.whl")):
            shutil.copy2(whl, wheels)
    return str(ctx)


def test_the_image_trains_and_a_killed_learner_container_resumes_from_its_volume(podman, tmp_path, base_port):
    if podman("image", "exists", BASE, check=False).returncode != 0:
        tar = str(tmp_path / "base.tar")
        subprocess.run(["mmdebstrap", "--variant=minbase", "--include=python3,python3-pip,ca-certificates",
                        "bookworm", tar], check=True, capture_output=True, timeout=600)
        podman("import", tar, BASE)
    ctx = context(tmp_path)
    args = ["--build-arg", f"BASE={BASE}"]
    cert = pip_setting("cert")
    if cert and os.path.isfile(cert):
        shutil.copy2(cert, os.path.join(ctx, "deploy", "wheels", "ca.pem"))
        args += ["--build-arg", "PIP_CERT=/wheels/ca.pem"]
    build = ("build", "--isolation", "chroot", "--network", "host", "-f", "deploy/Dockerfile", *args)
    podman(*build, "-t", IMAGE, ctx)
    rebuilt_after_a_one_line_change(podman, build, ctx)
    volumes = podman("volume", "ls", "-q").stdout.split()

    runs = tmp_path / "runs"
    runs.mkdir()
    os.chmod(runs, 0o777)  # the image's user (uid 10001) writes the run
    learner = ["run", "-d", "--name", NAMES[0], "--network", "host", "-v", f"{runs}:/runs", IMAGE, "learner",
               "--run-dir", "/runs/main", "--config", "/opt/doomfleet/configs/basic.toml", "--run.evaluate", "false",
               "--service.port", str(base_port), "--run.checkpoint_interval_s", "5", "--run.progress_interval_s", "1"]
    learner += ["--service.metrics_port", str(base_port + 4)]
    podman(*learner)
    health = {name: base_port + 5 + i for i, name in enumerate(NAMES[1:])}  # the actors' probe ports
    for name in NAMES[1:]:  # each with a CPU quota of one core, as a cluster's limit gives
        podman("run", "-d", "--name", name, "--network", "host", "--cpus", "1", IMAGE, "actor", "--learner",
               f"tcp://127.0.0.1:{base_port}", "--workers", "1", "--health-port", str(health[name]))
    try:
        # compose's healthchecks, run inside the image as compose runs them (on this test's ports)
        learner_probe = compose_healthcheck("learner", ":9100/", f":{base_port + 4}/")
        wait_until(lambda: podman("exec", NAMES[0], *learner_probe, check=False).returncode == 0, 120,
                   f"compose's healthcheck {learner_probe} to pass inside the learner container")
        for name in NAMES[1:]:
            probe = compose_healthcheck("actor", ":9101/", f":{health[name]}/")
            wait_until(lambda: podman("exec", name, *probe, check=False).returncode == 0, 120,
                       f"compose's healthcheck {probe} to pass inside {name}")
        for name in NAMES[1:]:  # a quota of 1 over every core: the cores are shared, so no pinning
            logs = podman("logs", name)
            assert "not pinning the actors to cores" in logs.stdout + logs.stderr, logs.stderr[-2000:]
        def last():
            rows = metrics_rows(str(runs / "main"))
            return rows[-1] if rows else {}

        wait_until(lambda: last().get("actors/live") == 2 and last().get("run/updates", 0) > 200, 240,
                   "two actor containers streaming to the learner container")
        wait_until(lambda: os.path.isfile(runs / "main" / "checkpoints" / "latest.json"), 30, "a periodic checkpoint")
        podman("kill", NAMES[0])  # SIGKILL: no final checkpoint, as a node that dies
        podman("rm", "-f", NAMES[0])
        before = last()["run/observations"]
        podman(*learner)
        wait_until(lambda: "resumed main" in podman("logs", NAMES[0]).stderr + podman("logs", NAMES[0]).stdout, 120,
                   "the new learner container to resume the run on its volume")
        wait_until(lambda: last().get("actors/live") == 2 and last().get("run/observations", 0) > before, 120,
                   "the actors to rejoin and experience to flow again")
        assert os.listdir(runs) == ["main"]  # the same run, carried on
    finally:
        for name in NAMES:
            podman("rm", "-f", name, check=False)
    assert podman("volume", "ls", "-q").stdout.split() == volumes  # no anonymous volume left behind


def compose_healthcheck(service: str, port: str, ours: str) -> list:
    """The command of compose's healthcheck for `service`, on this test's port."""
    check = yaml.safe_load(open(os.path.join(ROOT, "deploy", "compose.yaml")))["services"][service]["healthcheck"]
    assert check["test"][0] == "CMD"
    assert any(port in a for a in check["test"]), check
    return [a.replace(port, ours) for a in check["test"][1:]]


def rebuilt_after_a_one_line_change(podman, build, ctx) -> None:
    """A one-line change to the source rebuilds only the layers from the source's on: torch and
    the other dependencies come from the cache (the time and the image's size are printed; the
    figures are in BENCHMARKS.md)."""
    import time

    def layers(image):
        return json.loads(podman("image", "inspect", "--format", "{{json .RootFS.Layers}}", image).stdout)

    path = os.path.join(ctx, "common", "__init__.py")
    with open(path, "a") as fh:
        fh.write("# a one-line change\n")
    started = time.monotonic()
    podman(*build, "-t", IMAGE + "-changed", ctx)
    took = time.monotonic() - started
    before, after = layers(IMAGE), layers(IMAGE + "-changed")
    size = int(podman("image", "inspect", "--format", "{{.Size}}", IMAGE).stdout)
    print(f"\nimage {size / 1e9:.2f} GB; rebuilt after a one-line change in {took:.1f} s")
    same = next(i for i, (a, b) in enumerate(zip(before, after)) if a != b)
    # kept: the base's layers, then the user's, torch's, pyproject.toml's and the dependencies'
    assert len(before) == len(after) and same >= len(layers(BASE)) + 4, (same, before, after)
    podman("rmi", IMAGE + "-changed")
