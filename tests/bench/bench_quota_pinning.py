"""Actor containers under a CPU quota, or none: frames/s of two actor containers given `--cpus
1` each over the host's every core (or no limit at all, as compose runs them), against one
learner on the host (training off, so the actors set the pace), for each image, limit and
--pin-cpus given. With the quota ignored, `auto` pinned every container's worker to the mask's
first core; with no quota and no cpuset it did too (compose's scaled actors); now it pins only
cores that are the process's own.

    python tests/bench/bench_quota_pinning.py IMAGE[=LABEL] ... [--seconds 40]
    python tests/bench/bench_quota_pinning.py IMAGE --cpus 1 none --pins auto   # compose beside --cpus 1

IMAGE: podman images (built by tests/deploy/test_image.py, whose storage this uses: set
CONTAINERS_STORAGE_CONF and CONTAINERS_CONF as that test does, or let this script do it).
Prints a table and one JSON line."""
import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, os.path.dirname(os.path.dirname(HERE)))  # the project before tests/learner/
from procs import metrics_rows, stop  # noqa: E402

CACHE = os.environ.get("DOOMFLEET_PODMAN_CACHE", "/var/tmp/doomfleet-podman")
NAMES = ("dfl-bench-actor1", "dfl-bench-actor2")


def free_port() -> int:
    for port in range(21000, 30000, 10):
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                continue
            return port
    raise SystemExit("no free port")


def podman(*args, check=True):
    env = dict(os.environ)
    env.setdefault("CONTAINERS_STORAGE_CONF", os.path.join(CACHE, "storage.conf"))
    env.setdefault("CONTAINERS_CONF", os.path.join(CACHE, "containers.conf"))
    r = subprocess.run(["podman", *args], env=env, capture_output=True, text=True, timeout=300)
    if check and r.returncode:
        raise SystemExit(f"podman {' '.join(args[:3])}: {r.stderr[-2000:]}")
    return r


def one(image: str, pin: str, seconds: float, cpus: str = "1") -> float:
    """Frames/s the learner counted from the two containers over `seconds`, after a warm-up."""
    port = free_port()
    root = tempfile.mkdtemp(prefix="dfl-quota-")
    learner = subprocess.Popen([sys.executable, "-m", "learner", "--env.scenario", "basic", "--env.frame_skip", "4",
                                "--dqn.learning_starts", "1000000000", "--run.total_observations", "1000000000",
                                "--run.evaluate", "false", "--run.progress_interval_s", "1", "--run.run_root", root,
                                "--service.port", str(port)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        for name in NAMES:
            podman("rm", "-f", name, check=False)
            limit = [] if cpus == "none" else ["--cpus", cpus]
            podman("run", "-d", "--name", name, "--network", "host", *limit, image, "actor", "--learner",
                   f"tcp://127.0.0.1:{port}", "--workers", "1", "--pin-cpus", pin)

        def frames():
            runs = [os.path.join(root, d) for d in os.listdir(root)]
            rows = metrics_rows(runs[0]) if runs else []
            return (rows[-1].get("run/frames", 0), rows[-1].get("actors/live", 0)) if rows else (0, 0)

        deadline = time.monotonic() + 120
        while frames()[1] < 2 and time.monotonic() < deadline:
            time.sleep(1)
        time.sleep(10)  # warm-up: both games running
        f0, t0 = frames()[0], time.monotonic()
        time.sleep(seconds)
        return (frames()[0] - f0) / (time.monotonic() - t0)
    finally:
        for name in NAMES:
            podman("rm", "-f", name, check=False)
        stop(learner)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("images", nargs="+", help="IMAGE or IMAGE=LABEL")
    ap.add_argument("--seconds", type=float, default=40.0)
    ap.add_argument("--cpus", nargs="+", default=["1"], help="each container's --cpus, one run per value; none: no "
                    "limit (compose's default) (default: 1)")
    ap.add_argument("--pins", nargs="+", default=["auto", "none"], choices=["auto", "none"],
                    help="--pin-cpus values, one run each (default: auto none)")
    a = ap.parse_args()
    results = []
    for spec in a.images:
        image, _, label = spec.partition("=")
        for cpus in a.cpus:
            for pin in a.pins:
                fps = one(image, pin, a.seconds, cpus)
                results.append({"image": label or image, "cpus": cpus, "pin": pin, "frames_per_s": round(fps, 1)})
                print(f"{label or image:>20}  --cpus {cpus:<5} --pin-cpus {pin:<5} {fps:8.1f} frames/s", flush=True)
    print(json.dumps({"bench": "quota_pinning", "cores": os.cpu_count(), "results": results}))


if __name__ == "__main__":
    main()
