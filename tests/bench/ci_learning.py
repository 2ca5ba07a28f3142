"""The margin of CI's learning tests (tests/test_learns.py): run one of them N times, as the test
runs it, with a budget of your choosing, and print each run's evaluation beside the test's bar.
Shortening a learning test needs this evidence first: a bar met in one run says little.

    python tests/bench/ci_learning.py --algo dqn --observations 20000 --runs 4
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile

sys.path.insert(0, os.path.dirname(__file__))
sys.path.insert(0, os.path.dirname(os.path.dirname(__file__)))
# the project too, or tests/learner/ (a folder, not a package) would stand for the learner package
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
from learning import train_then_evaluate  # noqa: E402
from test_learns import BARS, STEPS, flags_of  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--algo", choices=sorted(BARS), default="dqn")
    ap.add_argument("--observations", type=int, default=0, help="the run's decisions (default: the test's own)")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--port", type=int, default=47300)
    ap.add_argument("--episodes", type=int, default=50, help="evaluation episodes (the test's 50)")
    args = ap.parse_args()
    bar = BARS[args.algo]
    print(f"{args.algo}: bar {bar} raw (and under {STEPS[args.algo]} of random's steps); {args.runs} runs")
    rows = []
    for i in range(args.runs):
        root = tempfile.mkdtemp(prefix="ci-learning-")
        r = train_then_evaluate(flags_of(args.algo, root, args.port, args.observations), root, args.episodes)
        ok = r["learned_raw"] >= bar and r["learned_steps"] < STEPS[args.algo] * r["random_steps"]
        rows.append(r)
        print(json.dumps({"run": i + 1, "observations": r["observations"], "updates": r["updates"],
                          "train_s": round(r["train_s"], 1), "learned_raw": round(r["learned_raw"], 1),
                          "random_raw": round(r["random_raw"], 1), "learned_steps": round(r["learned_steps"], 1),
                          "random_steps": round(r["random_steps"], 1), "passes": ok}), flush=True)
    raws = sorted(r["learned_raw"] for r in rows)
    print(f"learned raw: min {raws[0]:.1f}, median {raws[len(raws) // 2]:.1f}, max {raws[-1]:.1f}; "
          f"{sum(r['learned_raw'] >= bar for r in rows)} of {len(rows)} at the bar {bar} or above")


if __name__ == "__main__":
    main()
