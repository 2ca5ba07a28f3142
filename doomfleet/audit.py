"""Check a run's replay memory against its actors' audit records, transition by transition.

Train with `--dqn.replay_snapshot true` and start the actors with `--audit-dir DIR`; then

    doomfleet audit RUN_DIR DIR

rebuilds every transition of the latest checkpoint's replay snapshot from its frames and
compares it with the record its actor wrote before sending it. Exit status 1 if any is
corrupted (mixed up, stitched, damaged), foreign (no actor recorded it), duplicated, or lost
from the middle of an episode; 2 if the snapshot cannot be read or is malformed (its counters
missing, unknown, mistyped or negative, its arrays not fitting them). A snapshot of the older
layout (positional counters) is read as well (common/replay_format.py).
"""
from __future__ import annotations

import json
import os
import sys

from common.audit import check_replay, read_audits
from common.checkpoint import CheckpointError, replay_snapshot
from common.flags import add_options, read_options
from common.options import AuditOptions

FAILURES = ("corrupted", "foreign", "duplicated", "holes")


def add_args(p) -> None:
    p.add_argument("run_dir", help="the run directory (its checkpoints/ folder holds the snapshot)")
    p.add_argument("audit_dir", help="the folder the actors wrote with --audit-dir")
    add_options(p, AuditOptions)


def run(args) -> int:
    try:
        snap = replay_snapshot(os.path.join(args.run_dir, "checkpoints"))
    except CheckpointError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if not os.path.isdir(args.audit_dir):
        print(f"error: no audit folder at {args.audit_dir}", file=sys.stderr)
        return 2
    try:
        report = check_replay(snap, read_audits(args.audit_dir))
    except ValueError as e:
        print(f"error: the replay snapshot of {args.run_dir} is malformed: {e}", file=sys.stderr)
        return 2
    if read_options(args, AuditOptions).json:
        print(json.dumps(report))
    else:
        for k, v in report.items():
            print(f"{k:>16}  {v:,}")
    bad = [k for k in FAILURES if report[k]]
    print("FAIL: " + ", ".join(bad) if bad else f"OK: {report['matched']:,} transitions equal to what their actors sent",
          file=sys.stderr)
    return 1 if bad else 0
