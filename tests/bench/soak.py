"""Soak: DQN training for several minutes while actors are SIGKILLed at random, the learner is
restarted (SIGKILL and SIGTERM in turn, then --resume), and a fuzzer sends hostile messages to
every learner socket. At the end the replay memory is checked transition by transition against
what the actors recorded sending (common/audit.py).

    python tests/bench/soak.py --minutes 5 --workers 3

Figures: actors killed, replacements that joined and how fast (while the learner was up, and
over its restarts), learner restarts and how long it took to serve again, messages
fuzzed, answered and rejected, messages wrongly accepted (must be 0), transitions corrupted,
foreign, duplicated or lost from the middle of an episode (must be 0), what was in flight at
the kills, and peak memory of the learner and of the actor workers.
"""
from __future__ import annotations

import argparse
import glob
import os
import random
import signal
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np
import zmq

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [HERE, os.path.dirname(HERE), os.path.dirname(os.path.dirname(HERE))]
from harness import report  # noqa: E402
from hostile import junk, variants  # noqa: E402
from procs import actor_workers, engines_of, memory_kb, metrics_rows, stop  # noqa: E402

from common.audit import check_replay, read_audits  # noqa: E402
from common.checkpoint import replay_snapshot  # noqa: E402
from common.config import Config  # noqa: E402
from common.scenario import obs_spec  # noqa: E402
from protos import decode, encode  # noqa: E402


rows = metrics_rows


def counted(run_dir: str) -> int:
    """Rejections the learner (control and experience) and its policy service counted, as of the
    last metrics row of its life (a SIGKILLed learner's last second is missing)."""
    r = (rows(run_dir) or [{}])[-1]
    return r.get("wire/rejected", 0) + r.get("wire/rejected_by_policy_service", 0)


def hostile_messages(scenario: str, rng) -> dict:
    """Per socket, the invalid messages the fuzzer draws from (each rebuilt from a valid one)."""
    cfg = Config()
    cfg.env.scenario = scenario
    spec = obs_spec(cfg.env)
    frames = rng.integers(0, 255, (spec.history + spec.frames_per_step * 3, spec.height, spec.width), dtype=np.uint8)
    meta = {"actor_id": "fuzzer", "episode_id": 1, "seq": 0, "first": True, "terminal": False, "truncated": False,
            "n_steps": 3, "policy_version": 0, "chunk": 0}
    chunk = encode("experience", meta, {"frames": frames, "actions": np.zeros(3, np.int32),
                                        "rewards": np.zeros(3, np.float32), "raw_rewards": np.zeros(3, np.float32)})
    hello = encode("hello", {"actor_id": "x", "host": "h", "pid": 1, "role": "actor", "next_chunk": 0})
    act = encode("act", {"request_id": 1}, {"obs": np.zeros((1, spec.history, spec.height, spec.width), np.uint8)})
    return {"experience": [f for _, f in variants(chunk)],
            "control": [f for _, f in variants(hello)] + [f for _, f in variants(chunk, "weights")],
            "policy": [f for _, f in variants(act)] + [f for _, f in variants(hello)]}


class Fuzzer(threading.Thread):
    """Sends hostile messages to the learner's control, experience and policy sockets, and
    checks every reply: anything but an `error` to a hostile request was wrongly accepted."""

    def __init__(self, port: int, scenario: str, rate: float, seed: int):
        super().__init__(daemon=True)
        self.port, self.rate = port, rate
        self.rng = np.random.default_rng(seed)
        self.pool = hostile_messages(scenario, self.rng)
        self.stop = threading.Event()
        self.sent = {"control": 0, "experience": 0, "policy": 0}
        self.answered = self.unanswered = self.undelivered = 0
        self.wrongly_accepted: list = []

    def _pick(self, socket_name: str) -> list:
        if self.rng.random() < 0.3:
            return junk(self.rng)
        pool = self.pool[socket_name]
        return pool[int(self.rng.integers(len(pool)))]

    def _ask(self, ctx, port: int, frames: list) -> None:
        s = ctx.socket(zmq.DEALER)
        s.setsockopt(zmq.LINGER, 0)
        s.setsockopt(zmq.IDENTITY, b"fuzz-" + self.rng.bytes(6).hex().encode())  # a ROUTER ignores a reused identity
        s.connect(f"tcp://127.0.0.1:{port}")
        try:
            s.send_multipart(frames, zmq.NOBLOCK)
        except zmq.Again:
            self.undelivered += 1
            s.close()
            return
        if s.poll(1000):
            self.answered += 1
            try:
                kind = decode(s.recv_multipart()).kind
            except Exception as e:  # noqa: BLE001 - a reply we cannot read is itself a failure
                kind = f"unreadable ({e})"
            if kind != "error":
                self.wrongly_accepted.append(kind)
        else:
            self.unanswered += 1  # the learner is down (restarting)
        s.close()

    def run(self) -> None:
        ctx = zmq.Context()
        push = ctx.socket(zmq.PUSH)
        push.setsockopt(zmq.LINGER, 0)
        push.setsockopt(zmq.SNDHWM, 16)
        push.connect(f"tcp://127.0.0.1:{self.port + 1}")
        while not self.stop.is_set():
            which = ("control", "experience", "policy")[int(self.rng.integers(3))]
            frames = self._pick(which)
            if which == "experience":
                try:
                    push.send_multipart(frames, zmq.NOBLOCK)
                except zmq.Again:
                    self.undelivered += 1
            else:
                self._ask(ctx, self.port + (0 if which == "control" else 3), frames)
            self.sent[which] += 1
            self.stop.wait(1.0 / self.rate)
        ctx.destroy(linger=0)


class Watch(threading.Thread):
    """Samples memory of every process, and notes when each new actor's audit file appears (it
    is opened once the actor has its welcome)."""

    def __init__(self, audit_dir: str):
        super().__init__(daemon=True)
        self.audit_dir = audit_dir
        self.stop = threading.Event()
        self.pids: dict = {}  # role -> callable returning pids
        self.peak_kb: dict = {}
        self.seen: dict = {}  # audit file -> first seen

    def run(self) -> None:
        while not self.stop.is_set():
            for role, pids in list(self.pids.items()):
                for pid in pids():
                    m = memory_kb(pid)
                    if m:
                        self.peak_kb[role] = max(self.peak_kb.get(role, 0), m.get("hwm", 0), m.get("rss", 0))
            if os.path.isdir(self.audit_dir):
                for f in os.listdir(self.audit_dir):
                    self.seen.setdefault(f, time.monotonic())
            self.stop.wait(0.2)


def learner_cmd(args, root: str, run_dir: str | None) -> list:
    if run_dir:
        return [sys.executable, "-m", "learner", "--resume", run_dir, "--service.port", str(args.port)]
    return [sys.executable, "-m", "learner", "--run.run_root", root, "--service.port", str(args.port),
            "--env.scenario", args.scenario, "--dqn.replay_capacity", str(args.replay_capacity),
            "--dqn.replay_snapshot", "true", "--dqn.learning_starts", "1000", "--dqn.replay_ratio", str(args.replay_ratio),
            "--run.checkpoint_interval_s",
            str(args.checkpoint_s), "--run.total_observations", "1000000000", "--service.actor_timeout_s", "3",
            "--run.progress_interval_s", "1", "--run.evaluate", "false", "--run.torch_threads", "1"]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--minutes", type=float, default=5.0, help="length of the churn (default 5)")
    p.add_argument("--workers", type=int, default=3, help="actor worker processes (default 3)")
    p.add_argument("--scenario", default="basic", help="ViZDoom scenario (default basic: short episodes)")
    p.add_argument("--kill-every", type=float, default=5.0, help="mean seconds between actor SIGKILLs (default 5)")
    p.add_argument("--learner-every", type=float, default=60.0, help="seconds between learner restarts (default 60)")
    p.add_argument("--checkpoint-s", type=float, default=10.0, help="learner checkpoint interval (default 10)")
    p.add_argument("--fuzz-rate", type=float, default=50.0, help="hostile messages per second (default 50)")
    p.add_argument("--replay-capacity", type=int, default=150_000,
                   help="large enough that nothing is overwritten, so every transition is checked (default "
                   "150,000: 5.4 GiB of frames at most, touched only as they fill)")
    p.add_argument("--replay-ratio", type=float, default=0.0,
                   help="updates per observation (default 0: never throttle the actors, for the most traffic)")
    p.add_argument("--port", type=int, default=47310)
    p.add_argument("--seed", type=int, default=None)
    args = p.parse_args()
    seed = args.seed if args.seed is not None else int(time.time())
    rng = random.Random(seed)
    tmp = tempfile.mkdtemp(prefix="doomfleet-soak-")
    root, audit = os.path.join(tmp, "runs"), os.path.join(tmp, "audit")
    log = open(os.path.join(tmp, "learner.log"), "ab")
    learner = subprocess.Popen(learner_cmd(args, root, None), stdout=log, stderr=log)
    actors = subprocess.Popen([sys.executable, "-m", "actor", "--learner", f"tcp://127.0.0.1:{args.port}",
                               "--workers", str(args.workers), "--audit-dir", audit],
                              stdout=subprocess.DEVNULL, stderr=open(os.path.join(tmp, "actors.log"), "ab"))
    watch = Watch(audit)
    watch.pids = {"learner": lambda: [learner.pid], "actor_worker": lambda: actor_workers(actors.pid),
                  "game_engine": lambda: [e for w in actor_workers(actors.pid) for e in engines_of(w)]}
    watch.start()
    fuzzer = Fuzzer(args.port, args.scenario, args.fuzz_rate, seed)
    kills, kill_times, restarts, rejected = 0, [], {"SIGKILL": 0, "SIGTERM": 0}, 0
    down: list = []  # (from, to): the learner stopped until it served again
    print(f"soak for {args.minutes} min in {tmp} (seed {seed})", flush=True)
    try:
        deadline = time.time() + 180
        while not glob.glob(os.path.join(root, "*", "metrics.jsonl")) and time.time() < deadline:
            if learner.poll() is not None:
                raise SystemExit(f"the learner exited with {learner.returncode}; see {tmp}/learner.log")
            time.sleep(0.5)
        (run_dir,) = glob.glob(os.path.join(root, "*"))
        while len(watch.seen) < args.workers and time.time() < deadline:
            time.sleep(0.5)
        if len(watch.seen) < args.workers:
            raise SystemExit(f"the actors did not join; see {tmp}/actors.log")
        fuzzer.start()
        t0 = time.monotonic()
        end = t0 + 60 * args.minutes
        next_learner = t0 + args.learner_every
        while time.monotonic() < end:
            time.sleep(rng.uniform(0.2, 1.8) * args.kill_every)
            workers = actor_workers(actors.pid)
            if workers:
                os.kill(rng.choice(workers), signal.SIGKILL)
                kills += 1
                kill_times.append(time.monotonic())
            if time.monotonic() >= next_learner:
                how = "SIGKILL" if sum(restarts.values()) % 2 == 0 else "SIGTERM"
                down_from, n_rows = time.monotonic(), len(rows(run_dir))
                learner.send_signal(getattr(signal, how))
                if learner.wait(120) not in (0, -signal.SIGKILL):
                    raise SystemExit(f"the learner failed ({learner.returncode}); see {tmp}/learner.log")
                rejected += counted(run_dir)
                restarts[how] += 1
                learner = subprocess.Popen(learner_cmd(args, root, run_dir), stdout=log, stderr=log)
                while len(rows(run_dir)) <= n_rows + 1 and learner.poll() is None:  # resumed and serving
                    time.sleep(0.2)
                down.append((down_from, time.monotonic()))
                next_learner = time.monotonic() + args.learner_every
            r = (rows(run_dir) or [{}])[-1]
            print(f"  {time.monotonic() - t0:5.0f} s: {kills} actor kills, {sum(restarts.values())} learner restarts, "
                  f"{sum(fuzzer.sent.values())} fuzzed, {r.get('run/observations', 0):,} observations, "
                  f"{r.get('actors/live', 0)} actors", flush=True)
        time.sleep(10)  # let the last replacements join
        final = (rows(run_dir) or [{}])[-1]
        fuzzer.stop.set()
        fuzzer.join(10)
        learner.send_signal(signal.SIGTERM)
        learner.wait(120)
        rejected += counted(run_dir)
    finally:
        watch.stop.set()
        fuzzer.stop.set()
        stop(learner, actors)
    check = check_replay(replay_snapshot(os.path.join(run_dir, "checkpoints")), read_audits(audit))
    first_seen = sorted(watch.seen.values())
    rejoin, rejoin_up = [], []  # seconds from a kill to the next new actor joining
    for t in kill_times:
        later = [s for s in first_seen if s > t]
        if later:
            rejoin.append(later[0] - t)
            if not any(a < later[0] and t < b for a, b in down):  # the learner was up all along
                rejoin_up.append(later[0] - t)
    row = {
        "minutes": args.minutes, "workers": args.workers, "observations": final.get("run/observations"),
        "updates": final.get("run/updates"), "actors_killed": kills,
        "replacements_joined": len(watch.seen) - args.workers,
        "rejoin_s_p50": float(np.median(rejoin_up)) if rejoin_up else None,
        "rejoin_s_max": float(max(rejoin_up)) if rejoin_up else None,
        "rejoin_s_max_over_learner_restarts": float(max(rejoin)) if rejoin else None,
        "learner_down_s_max": float(max(b - a for a, b in down)) if down else None,
        "learner_sigkill": restarts["SIGKILL"], "learner_sigterm": restarts["SIGTERM"],
        "fuzzed": sum(fuzzer.sent.values()), **{f"fuzzed_{k}": v for k, v in fuzzer.sent.items()},
        "fuzz_answered": fuzzer.answered, "fuzz_unanswered": fuzzer.unanswered,
        "fuzz_undelivered": fuzzer.undelivered, "rejected_counted": rejected,
        "wrongly_accepted": len(fuzzer.wrongly_accepted) + check["foreign"],
        "replay_transitions": check["transitions"], "checked": check["checked"], "matched": check["matched"],
        "corrupted": check["corrupted"], "duplicated": check["duplicated"], "lost_mid_episode": check["holes"],
        "in_flight_tail": check["unheld_tail"], "in_flight_episodes": check["unheld_episodes"],
        "actors_at_end": final.get("actors/live"),
        **{f"peak_mb_{k}": round(v / 1024, 1) for k, v in watch.peak_kb.items()},
    }
    report("soak", [row], {"matched/checked": check["matched"] / max(1, check["checked"]),
                           "rejected_counted/fuzz_sent": rejected / max(1, row["fuzzed"])})
    if fuzzer.wrongly_accepted:
        print("wrongly accepted replies:", fuzzer.wrongly_accepted[:20])
    ok = row["wrongly_accepted"] == 0 and check["corrupted"] == check["duplicated"] == check["holes"] == 0
    print("PASS" if ok else "FAIL", f"(run files in {tmp})")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
