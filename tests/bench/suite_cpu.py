"""How heavy the test suite is: CPU-seconds of `python -m pytest` as CI runs it, per revision and
per test, each revision on a clean clone, one after the other (never at once):

    python tests/bench/suite_cpu.py --revs 9b3eadd HEAD --json /tmp/suite.json

Each revision: a clone under --work, its venv (`pip install torch==2.13.0 && pip install -e
".[test]"`, as .ci/run), `.venv-checkov` linked to a checkov venv built once, then `python -m
pytest` with CI=true (a missing tool fails, as on CI). Measured:

- waited: user + sys CPU of pytest and of every process reaped below it (/usr/bin/time's figure);
- orphans: processes whose parent exited without reaping them (the actors' fork servers and so
  their workers and games, podman's conmon and its containers). This script is their child
  subreaper: they are reaped here, promptly, as init would, and counted apart (cpu_total is
  both). What still runs 20 s after pytest ended is listed, terminated by pid and counted too;
- per test (a plugin written into --work, loaded with -p from PYTHONPATH): CPU of the xdist worker
  and of the children it reaped, over setup + call + teardown (a module's fixtures fall to its
  first and last test). A test's processes that the worker does not reap are NOT in that
  figure; the "+" beside it is the orphans' CPU given to the test whose Python process last
  started or forked with the orphan's pid (conmon and the like go to no test). Collection and
  xdist's own start are only in the totals;
- Python processes (a sitecustomize.py beside the plugin): each start and os.fork is counted
  under the test then running (PYTEST_CURRENT_TEST); a normal exit logs its own CPU and whether
  it imported torch (a killed process logs no exit; one given an environment without PYTHONPATH
  is not seen). `python -c "import torch"` is timed alone for scale.

Other load on the machine is in every figure (load averages are printed): compare revisions in one
sitting. Podman's layer cache (/var/tmp/doomfleet-podman) is the machine's: on a cold one the image
test builds its base and torch layer too, so each revision says whether it was warm.
"""
from __future__ import annotations

import argparse
import ctypes
import glob
import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter, defaultdict

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PODMAN_CACHE = os.environ.get("DOOMFLEET_PODMAN_CACHE", "/var/tmp/doomfleet-podman")
PR_SET_CHILD_SUBREAPER = 36
PLUGIN = '''import json, os, resource, time
import pytest
_reports = {}
def _cpu():
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime
def pytest_runtest_logreport(report):
    _reports.setdefault(report.nodeid, []).append(report)
@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item, nextitem):
    c0, t0 = _cpu(), time.monotonic()
    try:
        return (yield)
    finally:
        reps = _reports.pop(item.nodeid, [])
        out = ("error" if any(r.failed and r.when != "call" for r in reps) else "failed" if any(r.failed for r in reps)
               else "skipped" if any(r.skipped for r in reps) else "passed")
        path = os.path.join(os.environ["SUITE_CPU_OUT"], f"tests-{os.environ.get('PYTEST_XDIST_WORKER', 'main')}.jsonl")
        with open(path, "a") as fh:
            fh.write(json.dumps({"nodeid": item.nodeid, "cpu": round(_cpu() - c0, 3),
                                 "wall": round(time.monotonic() - t0, 3), "outcome": out}) + "\\n")
'''
SITE = '''import os, sys
def _log(*f):
    fd = os.open(os.environ["SUITE_CPU_PROCS"], os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    line = "\\t".join(str(x).replace("\\t", " ").replace("\\n", " ") for x in f) + "\\n"
    os.write(fd, line.encode(errors="replace"))
    os.close(fd)
def _test():
    return os.environ.get("PYTEST_CURRENT_TEST", "-").rsplit(" (", 1)[0]
if os.environ.get("SUITE_CPU_PROCS"):
    import atexit
    _log("S", os.getpid(), _test())
    os.register_at_fork(after_in_child=lambda: _log("F", os.getpid(), _test()))
    atexit.register(lambda: _log("E", os.getpid(), round(sum(os.times()[:2]), 3), int("torch" in sys.modules),
                                 _test(), " ".join(sys.argv[:3])[-160:]))
'''


def cpu_of(ru) -> float:
    return ru.ru_utime + ru.ru_stime


def lines(path: str) -> list:
    if not os.path.exists(path):
        return []
    with open(path) as fh:
        return fh.read().splitlines()


def sh(cmd: list, log: str, **kw) -> str:
    with open(log, "a") as fh:
        return subprocess.run(cmd, check=True, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=fh, text=True,
                              **kw).stdout.strip()


def alone_cpu(py: str, code: str) -> float:
    """The least CPU of `python -c code` in three runs."""
    return round(min(cpu_of(os.wait4(os.posix_spawn(py, [py, "-c", code], os.environ), 0)[2]) for _ in range(3)), 2)


def prepare(rev: str, work: str, checkov: str) -> tuple:
    sha = sh(["git", "rev-parse", "--short", rev + "^{commit}"], os.devnull, cwd=ROOT)
    clone, log = os.path.join(work, sha), os.path.join(work, sha + "-install.log")
    subprocess.run(["rm", "-rf", clone, clone + "-out"], check=True)
    sh(["git", "clone", "-q", "--no-checkout", ROOT, clone], log)
    sh(["git", "checkout", "-q", "--detach", sha], log, cwd=clone)
    sh([sys.executable, "-m", "venv", ".venv"], log, cwd=clone)
    pip = [os.path.join(clone, ".venv", "bin", "python"), "-m", "pip", "install", "-q"]
    sh(pip + ["torch==2.13.0"], log, cwd=clone)
    sh(pip + ["-e", ".[test]"], log, cwd=clone)
    os.symlink(checkov, os.path.join(clone, ".venv-checkov"))
    return clone, sha


def reap(pytest_pid: int, procs: str) -> tuple:
    """Reap pytest and every orphan reparented here until none is left; what still runs 20 s
    after pytest: SIGTERM, then SIGKILL. Returns (pytest's CPU, exit code, end), the orphans
    (pid, CPU, the process log's size when reaped) and what was left running."""
    orphans, left, mine, deadline = [], {}, None, float("inf")
    while True:
        try:
            pid, status, ru = os.wait4(-1, 0 if mine is None else os.WNOHANG)
        except ChildProcessError:
            return mine, orphans, left
        if pid == pytest_pid:
            mine, deadline = (cpu_of(ru), os.waitstatus_to_exitcode(status), time.monotonic()), time.monotonic() + 20
        elif pid:
            orphans.append((pid, cpu_of(ru), os.path.getsize(procs) if os.path.exists(procs) else 0))
        elif time.monotonic() < deadline:
            time.sleep(0.5)
        else:
            ps = subprocess.run(["ps", "-o", "pid=,args=", "--ppid", str(os.getpid())], capture_output=True, text=True,
                                check=False)
            for line in ps.stdout.splitlines():
                pid, args = line.split(None, 1)
                if "ps -o pid=" not in args:
                    left.setdefault(pid, args[:120])
                    os.kill(int(pid), signal.SIGKILL if time.monotonic() > deadline + 4 else signal.SIGTERM)
            time.sleep(5)


def python_processes(path: str, orphans: list) -> tuple:
    """Per test: the Python processes started, those that exited with torch, the orphans' CPU
    (each orphan is the test's whose process last started or forked with its pid); the totals."""
    per, cmds, exits, seen, offset = defaultdict(Counter), Counter(), [], defaultdict(list), 0
    with open(path, "rb") if os.path.exists(path) else open(os.devnull, "rb") as fh:
        for raw in fh:
            f, offset = raw.decode(errors="replace").rstrip("\n").split("\t"), offset + len(raw)
            if f[0] in ("S", "F"):
                per[f[2]]["py" if f[0] == "S" else "forks"] += 1
                seen[f[1]].append((offset, f[2]))
            elif len(f) >= 6:
                exits.append((float(f[2]), int(f[3])))
                per[f[4]]["torch"] += int(f[3])
                w = f[5].split() or ["?"]
                cmds[" ".join(["/".join(w[0].split("/")[-2:])] + [x for x in w[1:2] if x.isidentifier()])] += 1
    for pid, cpu, size in orphans:
        owner = [test for at, test in seen.get(str(pid), []) if at <= size][-1:] or ["-"]
        per[owner[0]]["orphan_cpu"] += cpu
    return per, {
        "py_starts": sum(c["py"] for c in per.values()), "py_outside_tests": per["-"]["py"],
        "forks": sum(c["forks"] for c in per.values()), "py_exits": len(exits),
        "py_exit_cpu": round(sum(c for c, _ in exits), 1), "py_torch": sum(t for _, t in exits),
        "py_torch_cpu": round(sum(c for c, t in exits if t), 1), "py_commands": cmds.most_common(12),
        "cpu_orphans": round(sum(c for _, c, _ in orphans), 1), "orphans": len(orphans),
        "cpu_orphans_no_test": round(per["-"]["orphan_cpu"], 1)}


def run_suite(label: str, clone: str, plugdir: str, extra: list) -> dict:
    out, venv = clone + "-out", os.path.join(clone, ".venv")
    os.makedirs(out)
    mine = os.path.join(os.environ.get("VIRTUAL_ENV", "/nonexistent"), "bin")
    path = os.pathsep.join([venv + "/bin"] + [p for p in os.environ["PATH"].split(os.pathsep) if p != mine])
    procs = os.path.join(out, "procs.tsv")
    env = dict(os.environ, CI="true", PATH=path, VIRTUAL_ENV=venv, PYTHONPATH=plugdir, SUITE_CPU_OUT=out,
               SUITE_CPU_PROCS=procs)
    py = venv + "/bin/python"
    r = {"podman_cache_warm": os.path.isdir(os.path.join(PODMAN_CACHE, "storage")), "load_before": os.getloadavg(),
         "torch_import_cpu": alone_cpu(py, "import torch"), "python_start_cpu": alone_cpu(py, "pass")}
    prctl = ctypes.CDLL(None, use_errno=True).prctl
    prctl(PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0)
    t0, stop = time.monotonic(), threading.Event()

    def progress():
        while not stop.wait(60):
            done = sum(len(lines(f)) for f in glob.glob(os.path.join(out, "tests-*.jsonl")))
            print(f"  [{label}] {time.monotonic() - t0:5.0f} s, {done} tests done, load {os.getloadavg()[0]:.1f}",
                  flush=True)
    threading.Thread(target=progress, daemon=True).start()
    with open(os.path.join(out, "pytest.log"), "w") as log:
        p = subprocess.Popen([py, "-m", "pytest", "-p", "suite_cpu_plugin", *extra], cwd=clone, env=env,
                             stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT)
        (waited, rc, t1), orphans, left = reap(p.pid, procs)
        p.returncode = rc
    stop.set()
    prctl(PR_SET_CHILD_SUBREAPER, 0, 0, 0, 0)
    tests = {}
    for f in glob.glob(os.path.join(out, "tests-*.jsonl")):
        tests.update((t["nodeid"], t) for t in map(json.loads, lines(f)))
    per, totals = python_processes(procs, orphans)
    for nodeid, t in tests.items():
        c = per.get(nodeid, Counter())
        t.update(py=c["py"], forks=c["forks"], torch=c["torch"], orphan_cpu=round(c["orphan_cpu"], 1))
        t["all_cpu"] = round(t["cpu"] + t["orphan_cpu"], 1)
    return dict(r, rc=rc, wall=round(t1 - t0, 1), cpu_total=round(waited + totals["cpu_orphans"], 1),
                cpu_waited=round(waited, 1), left_running=left, load_after=os.getloadavg(), **totals,
                counts=dict(Counter(t["outcome"] for t in tests.values())), tests=tests,
                summary=lines(os.path.join(out, "pytest.log"))[-1:])


def table(results: list, top: int) -> None:
    def show(v):
        return (",".join(f"{k}={x}" for k, x in v.items()) if isinstance(v, dict) else
                "/".join(f"{x:.1f}" for x in v) if isinstance(v, tuple) else str(v))
    print(f"\n{'':>19}" + "".join(f"{r['rev'][:20]:>22}" for r in results))
    for key in ("sha", "cpu_total", "cpu_waited", "cpu_orphans", "cpu_orphans_no_test", "orphans", "wall", "rc",
                "counts", "py_starts", "py_outside_tests", "forks", "py_exits", "py_exit_cpu", "py_torch",
                "py_torch_cpu", "torch_import_cpu", "python_start_cpu", "podman_cache_warm", "load_before",
                "load_after"):
        print(f"{key:>19}" + "".join(f"{show(r[key]):>22}" for r in results))
    for r in results:
        print(f"\n{r['rev']}: {r['summary']}; left running: {r['left_running'] or 'none'}\n  Python processes that "
              "exited normally, by command: " + ", ".join(f"{c} {n}" for c, n in r["py_commands"]))
    head = "CPU-s: the worker's + orphans'; {}Python processes started/with torch at exit/forked"
    ids = sorted({i for r in results for i in r["tests"]},
                 key=lambda i: -max(r["tests"].get(i, {}).get("all_cpu", 0) for r in results))
    print(f"\nTop {top} tests by CPU-s (per revision: {head.format('wall s; ')}; outcome)")
    cell = "{cpu:>7.1f} +{orphan_cpu:>6.1f} {wall:>5.0f} {py:>3}/{torch:<2}/{forks:<3} {outcome:<7}"
    for i in ids[:top]:
        print("".join(cell.format(**r["tests"][i]) if i in r["tests"] else f"{'-':>7}{'':36}" for r in results) + i)
    files = defaultdict(lambda: [Counter() for _ in results])
    for k, r in enumerate(results):
        for i, t in r["tests"].items():
            files[i.split("::")[0]][k].update({key: t[key] for key in ("cpu", "orphan_cpu", "py", "torch", "forks")},
                                              n=1)
    print(f"\nPer file (per revision: {head.format('')}; tests)")
    for name, per in sorted(files.items(), key=lambda kv: -max(f["cpu"] + f["orphan_cpu"] for f in kv[1])):
        print("".join(f"{f['cpu']:>7.1f} +{f['orphan_cpu']:>6.1f} {f['py']:>4}/{f['torch']:<3}/{f['forks']:<4} "
                      f"{f['n']:>4}  " for f in per) + name)
    print("\nIn tests (the workers' figures): " + ", ".join(
        f"{r['rev']} {sum(t['cpu'] for t in r['tests'].values()):.0f} CPU-s" for r in results))
    for r in results[1:]:
        print(f"Ratio {r['rev']} / {results[0]['rev']}: CPU total {r['cpu_total'] / results[0]['cpu_total']:.2f}, "
              f"waited {r['cpu_waited'] / results[0]['cpu_waited']:.2f}, wall {r['wall'] / results[0]['wall']:.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--revs", nargs="+", default=["HEAD"], help="git revisions of this repository (default: HEAD)")
    ap.add_argument("--work", help="folder for the clones, venvs and logs (default: a new temp folder, kept)")
    ap.add_argument("--json", help="write every figure, per test too, to this file")
    ap.add_argument("--pytest-args", default="", help='extra arguments for pytest, one string: "-m \'not slow\'"')
    ap.add_argument("--checkov", default=os.path.join(tempfile.gettempdir(), "suite-cpu-venv-checkov"),
                    help="a venv with checkov==3.4.5 (built there if missing) that each clone's .venv-checkov links to")
    ap.add_argument("--top", type=int, default=40, help="how many tests to list (default 40)")
    args = ap.parse_args()
    work, checkov = os.path.abspath(args.work or tempfile.mkdtemp(prefix="suite-cpu-")), os.path.abspath(args.checkov)
    plugdir = os.path.join(work, "plugin")
    os.makedirs(plugdir, exist_ok=True)
    for name, text in (("suite_cpu_plugin.py", PLUGIN), ("sitecustomize.py", SITE)):
        with open(os.path.join(plugdir, name), "w") as fh:
            fh.write(text)
    if not os.path.exists(os.path.join(checkov, "bin", "checkov")):
        print(f"building {checkov} (checkov==3.4.5)", flush=True)
        sh([sys.executable, "-m", "venv", checkov], os.path.join(work, "checkov.log"))
        sh([os.path.join(checkov, "bin", "pip"), "install", "-q", "checkov==3.4.5"], os.path.join(work, "checkov.log"))
    for tool in ("podman", "mmdebstrap", "runc", "docker-compose", "kubectl"):
        if shutil.which(tool) is None:
            print(f"warning: no {tool}: with CI=true its tests fail (.ci/run installs it)", flush=True)
    results = []
    for n, rev in enumerate(args.revs, 1):
        label, t0 = f"{n}/{len(args.revs)} {rev}", time.monotonic()
        print(f"[{label}] clone and install under {work}", flush=True)
        clone, sha = prepare(rev, work, checkov)
        print(f"[{label}] {sha} installed in {time.monotonic() - t0:.0f} s; python -m pytest {args.pytest_args}",
              flush=True)
        r = dict(rev=rev, sha=sha, **run_suite(label, clone, plugdir, shlex.split(args.pytest_args)))
        print(f"[{label}] {r['cpu_total']} CPU-s ({r['cpu_orphans']} of orphans) in {r['wall']} s: {r['summary']}",
              flush=True)
        results.append(r)
        if args.json:
            with open(args.json, "w") as fh:
                json.dump(results, fh, indent=1)
    table(results, args.top)


if __name__ == "__main__":
    main()
