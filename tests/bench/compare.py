"""Run one benchmark on a base commit and on the working tree, alternating, in one run: the
figures of a change beside those of the code before it, under the same machine noise.

    python tests/bench/compare.py --base 4500727 --rounds 1 -- bench_pipeline.py --workers 1 2 --seconds 20

The base is checked out into a temporary git worktree (removed at the end); each round runs the
benchmark there and here, one after the other, with that tree first on the import path (the
script itself from each tree, or from the working tree with --script-here). The
benchmark's own output is shown as it runs, and its JSON lines are gathered in a summary.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))


def run_in(tree: str, bench: list, timeout_s: float, script_tree: str | None = None) -> list:
    env = dict(os.environ, PYTHONPATH=tree)
    script = os.path.join(script_tree or tree, "tests", "bench", bench[0])
    os.makedirs(os.path.join(tree, "_vizdoom"), exist_ok=True)  # games starting at once race to make it
    p = subprocess.Popen([sys.executable, script, *bench[1:]], cwd=tree, env=env, stdout=subprocess.PIPE, text=True,
                         start_new_session=True)
    try:
        out, _ = p.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        raise SystemExit(f"{bench[0]} took over {timeout_s:.0f} s in {tree}; stopped") from None
    print(out, flush=True)
    if p.returncode != 0:
        raise SystemExit(f"{bench[0]} failed in {tree} (exit {p.returncode})")
    return [json.loads(line[5:]) for line in out.splitlines() if line.startswith("JSON ")]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", required=True, help="the commit to compare with (e.g. the one before a change)")
    ap.add_argument("--rounds", type=int, default=1, help="base/working-tree pairs to run")
    ap.add_argument("--timeout-s", type=float, default=3600, help="stop a benchmark run that takes longer")
    ap.add_argument("--script-here", action="store_true",
                    help="run the working tree's copy of the benchmark in both trees (one the base lacks); "
                         "the code it measures still comes from each tree")
    ap.add_argument("bench", nargs=argparse.REMAINDER, help="-- SCRIPT ARGS...: a script in tests/bench and its flags")
    args = ap.parse_args()
    bench = args.bench[1:] if args.bench[:1] == ["--"] else args.bench
    if not bench:
        ap.error("name the benchmark after --")
    base = tempfile.mkdtemp(prefix="bench-base-")
    subprocess.run(["git", "-C", ROOT, "worktree", "add", "--detach", base, args.base], check=True,
                   stdout=subprocess.DEVNULL)
    results = {"base": [], "change": []}
    try:
        for r in range(args.rounds):
            for label, tree in (("base", base), ("change", ROOT)):
                print(f"### round {r + 1}: {label} ({args.base if label == 'base' else 'working tree'})", flush=True)
                results[label] += run_in(tree, bench, args.timeout_s, ROOT if args.script_here else None)
    finally:
        subprocess.run(["git", "-C", ROOT, "worktree", "remove", "--force", base], check=False)
    print("COMPARE " + json.dumps({"base": args.base, "bench": bench, **results}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
