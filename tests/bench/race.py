"""The learning race: systems one after the other, each for the same wall time on the same
scenario, frame skip, decision interval and cores, and when each reaches each score.

    python tests/bench/race.py --scenario basic --seconds 300 --systems dqn a3c sf \\
        --sf-python /path/to/sf-venv/bin/python

Systems:
- `dqn`, `a3c`: `doomfleet train` with the scenario's preset (configs/<scenario>.toml) and
  `--run.algo`, its learner and `--workers` actors on this machine; the score is the learner's
  mean raw ViZDoom reward of the last 100 training episodes (counted once 100 have finished),
  and the final checkpoint is then evaluated for `--episodes` episodes.
- `collect`, `collect-a3c`: the same preset's DQN (A3C) actors and learner with learning never
  starting: collection alone, the yardstick for "the learner is not the bound" (dqn's
  decisions/s over collect's, a3c's over collect-a3c's).
- `sf`: Sample Factory's APPO (its `sf_examples.vizdoom.train_vizdoom`, defaults, `--workers`
  workers x `--sf-envs` envs, CPU) from a Python that has it installed (a venv of its own:
  `pip install torch==2.13.0`, then `pip install vizdoom sample-factory`). Its score is its
  "Avg episode reward" line (the last 100 episodes) rescaled to raw ViZDoom reward (its
  doom_basic reports rewards x 0.01). On `deathmatch` it runs tests/bench/sf_deathmatch.py: an
  environment spec of its own for the thesis's deathmatch.cfg with its 7 buttons (and Sample
  Factory's no-op) and the game's reward; its final weights are then played --episodes episodes
  by Sample Factory's own `enjoy`, each episode's kills counted from the game as doomfleet's
  evaluation counts them.

On `deathmatch` the game's reward pays by monster, not one a kill: the race compares the kills
per episode of each side's final weights, played --episodes episodes, beside each side's
training reward.

Both sides decide every 4 tics (frame skip 4; the presets repeat each action once) and are
timed from the launch of their command to the moment this script reads the score, so start-up
counts. The script prints a table (time to each threshold, final and evaluation scores, tics/s,
decisions/s), the goals met or missed, one JSON line, and writes curves.png and curves.json
under --out.
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import re
import shlex
import signal
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(__file__))
from harness import report  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SCENARIOS = {
    # thresholds in raw ViZDoom reward; SF's env name and the factor back to raw reward
    "basic": {"thresholds": (50.0, 80.0), "sf_env": "doom_basic", "sf_to_raw": 100.0},
    # +1 a kill, -1 at death: a raw 10 is at least 10 kills
    "defend_the_center": {"thresholds": (5.0, 10.0), "sf_env": "doom_defend_the_center", "sf_to_raw": 1.0},
    # the thesis's: the game's reward by monster (thresholds in it); the goal compares evaluation kills
    "deathmatch": {"thresholds": (10.0, 20.0), "sf_env": "doom_thesis_deathmatch", "sf_to_raw": 1.0},
}
SF_DEATHMATCH = os.path.join(os.path.dirname(os.path.abspath(__file__)), "sf_deathmatch.py")
FRAME_SKIP = 4  # the presets' and Sample Factory's
COLLECT = ("collect", "collect-a3c")  # collection alone: DQN's actors, A3C's

def first_time(curve: list, threshold: float):
    """Seconds until the score first reached threshold, or None."""
    return next((t for t, score, *_ in curve if score is not None and score >= threshold), None)


def stop(proc: subprocess.Popen, grace_s: float = 90.0) -> None:
    """Ctrl-C the whole process group (a final checkpoint), then kill what is left."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(grace_s)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def run_doomfleet(system: str, args, out: str) -> dict:
    root = tempfile.mkdtemp(prefix=f"race-{system}-", dir=out)
    # DQN keeps the preset's budget (its learning rate decays over it); the race stops at --seconds
    algo = {"collect": "dqn", "collect-a3c": "a3c"}.get(system, system)
    preset = os.path.join(ROOT, "configs", f"{args.scenario}_{algo}.toml")  # configs/deathmatch_a3c.toml
    if not os.path.isfile(preset):
        preset = os.path.join(ROOT, "configs", f"{args.scenario}.toml")
    flags = ["--config", preset, "--run.algo", algo, "--run.run_root", root,
             "--service.port", str(args.port), "--workers", str(args.workers), "--run.evaluate", "false",
             "--run.progress_interval_s", "1",
             "--run.checkpoint_interval_s", str(10**6)]
    if system in COLLECT:
        flags += [f"--{algo}.learning_starts", str(10**9)]
    if system != "dqn":  # the whole wall time, at the preset's first learning rate, unless --train-args sets it
        flags += ["--run.total_observations", str(10**9)]
    flags += shlex.split(args.train_args)  # last, so that they win
    log = open(os.path.join(root, "train.log"), "w")
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "doomfleet.cli", "train", *flags], cwd=ROOT, stdout=log,
                            stderr=subprocess.STDOUT, start_new_session=True)
    curve, seen, last = [], 0, {}
    try:
        while time.monotonic() - t0 < args.seconds and proc.poll() is None:
            time.sleep(0.5)
            paths = glob.glob(os.path.join(root, "*__*__*", "metrics.jsonl"))
            if not paths:
                continue
            lines = open(paths[0]).read().splitlines()
            now = time.monotonic() - t0
            for line in lines[seen:]:
                try:
                    row = json.loads(line)
                except ValueError:
                    break  # a line still being written: read it next time
                seen += 1
                last = row
                score = row.get("charts/raw_score_mean") if row.get("run/episodes", 0) >= 100 else None
                curve.append((now, score, row.get("run/frames", 0) * FRAME_SKIP, row.get("run/observations", 0)))
    finally:
        stop(proc)
    if proc.returncode not in (0, -signal.SIGINT, 130) and not curve:
        raise RuntimeError(f"{system} failed; see {log.name}")
    row = summary(system, curve, args)
    row["updates_per_s"] = last.get("run/updates", 0) / max(curve[-1][0], 1e-9) if curve else 0.0
    if system not in COLLECT and args.episodes:
        row.update(evaluate_final(root, args.episodes))
    return {"row": row, "curve": curve}


def evaluate_final(root: str, episodes: int) -> dict:
    from actor.evaluate import evaluate
    from common.checkpoint import load_latest, network_weights
    from common.config import Config

    (run_dir,) = glob.glob(os.path.join(root, "*__*__*"))
    cfg = Config.from_dict(json.load(open(os.path.join(run_dir, "config.json"))))
    _, net, weights = network_weights(load_latest(os.path.join(run_dir, "checkpoints")))
    out = evaluate(cfg.env, net, weights, episodes, cfg.dqn.eval_epsilon)  # A3C samples its policy
    return {"eval_raw": out["raw_score_mean"], "eval_kills": out["kills_mean"], "eval_episodes": episodes}


SF_REWARD = re.compile(r"Avg episode reward: \[\(0, '(-?[0-9.]+)'\)\]")
SF_FRAMES = re.compile(r"Total num frames: (\d+)")


def run_sf(args, out: str) -> dict:
    spec = SCENARIOS[args.scenario]
    train_dir = tempfile.mkdtemp(prefix="race-sf-", dir=out)
    common = ["--experiment", "race", "--train_dir", train_dir, "--device", "cpu"]
    if args.scenario == "deathmatch":  # an environment spec of its own (sf_deathmatch.py)
        cmd = [args.sf_python, SF_DEATHMATCH, "train", "--kills-log", os.path.join(train_dir, "train_kills.jsonl")]
    else:
        cmd = [args.sf_python, "-m", "sf_examples.vizdoom.train_vizdoom", "--env", spec["sf_env"]]
    cmd += [*common, "--num_workers", str(args.workers), "--num_envs_per_worker", str(args.sf_envs),
            "--train_for_seconds", str(int(args.seconds)), "--seed", "1"]
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    curve, tics = [], 0
    log = open(os.path.join(train_dir, "train.log"), "w")
    try:
        for line in proc.stdout:
            log.write(line)
            now = time.monotonic() - t0
            if (m := SF_FRAMES.search(line)):
                tics = int(m.group(1))  # env frames counted with the frame skip: game tics
            if (m := SF_REWARD.search(line)):
                curve.append((now, float(m.group(1)) * spec["sf_to_raw"], tics, tics // FRAME_SKIP))
            if now > args.seconds + 120:
                break
    finally:
        stop(proc)
    if not curve:
        raise RuntimeError(f"Sample Factory reported no score; see {log.name}")
    row = summary("sf", curve, args)
    if args.scenario == "deathmatch" and args.episodes:
        row.update(sf_evaluate(args, common, train_dir))
    return {"row": row, "curve": curve}


def sf_evaluate(args, common: list, train_dir: str) -> dict:
    """Sample Factory's final weights played --episodes episodes by its own enjoy (its policy
    sampled, as doomfleet's A3C evaluation samples), each episode's kills from the game."""
    kills_log = os.path.join(train_dir, "eval_kills.jsonl")
    r = subprocess.run([args.sf_python, SF_DEATHMATCH, "enjoy", "--kills-log", kills_log, *common, "--no_render",
                        "--max_num_episodes", str(args.episodes)], capture_output=True, text=True,
                       timeout=3600 + 30 * args.episodes)
    with open(os.path.join(train_dir, "enjoy.log"), "w") as fh:
        fh.write(r.stdout + r.stderr)
    episodes = [json.loads(line) for line in open(kills_log)] if os.path.isfile(kills_log) else []
    if not episodes:
        raise RuntimeError(f"Sample Factory's enjoy played no episode; see {train_dir}/enjoy.log")
    kills = [e["kills"] for e in episodes[:args.episodes]]
    return {"eval_kills": sum(kills) / len(kills), "eval_raw": sum(e["reward"] for e in episodes) / len(episodes),
            "eval_episodes": len(kills)}


def summary(system: str, curve: list, args) -> dict:
    row = {"system": system}
    for th in SCENARIOS[args.scenario]["thresholds"]:
        row[f"s_to_{th:g}"] = first_time(curve, th)
    scored = [c for c in curve if c[1] is not None]
    row["final_score"] = scored[-1][1] if scored else None
    row["best_score"] = max(c[1] for c in scored) if scored else None
    t_end = curve[-1][0] if curve else 0.0
    row["tics_per_s"] = curve[-1][2] / t_end if curve else 0.0
    row["decisions_per_s"] = curve[-1][3] / t_end if curve else 0.0
    # from the first decision on: start-up left out, so runs of different lengths compare
    going = [c for c in curve if c[3] > 0]
    span = going[-1][0] - going[0][0] if len(going) > 1 else 0.0
    row["decisions_per_s_running"] = (going[-1][3] - going[0][3]) / span if span > 0 else 0.0
    return row


def plot(results: dict, args, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    for name, res in results.items():
        pts = [(t, s) for t, s, *_ in res["curve"] if s is not None]
        if pts:
            ax.plot(*zip(*pts), label=name)
    for th in SCENARIOS[args.scenario]["thresholds"]:
        ax.axhline(th, color="grey", lw=0.8, ls="--")
    ax.set_xlabel("wall-clock seconds from launch")
    ax.set_ylabel("mean raw reward, last 100 training episodes")
    ax.set_title(f"{args.scenario}: {args.workers} workers, {os.cpu_count()} cores, frame skip {FRAME_SKIP}")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def goals(rows: dict, args) -> dict:
    """The issue's goals, as 1 (met) or 0 (missed); only those this race measured."""
    out, sf = {}, rows.get("sf")
    top = SCENARIOS[args.scenario]["thresholds"][-1]
    limit = {"basic": 150.0, "defend_the_center": 1800.0, "deathmatch": 3600.0}[args.scenario]
    for name in ("dqn", "a3c"):
        r = rows.get(name)
        if r is None:
            continue
        t = r[f"s_to_{top:g}"]
        out[f"goal {name}: {top:g} within {limit:g} s"] = float(t is not None and t <= limit)
        if sf is not None:
            t_sf = sf[f"s_to_{top:g}"]
            ahead = t is not None and (t_sf is None or t <= (0.5 if args.scenario == "basic" else 1.0) * t_sf)
            out[f"goal {name}: {'under half of' if args.scenario == 'basic' else 'ahead of'} sf's time"] = float(ahead)
        if args.scenario == "deathmatch" and sf is not None and r.get("eval_kills") is not None \
                and sf.get("eval_kills") is not None:  # the game pays by monster: kills, played alike
            out[f"{name} evaluation kills / sf's"] = r["eval_kills"] / max(sf["eval_kills"], 1e-9)
            out[f"goal {name}: more evaluation kills than sf"] = float(r["eval_kills"] > sf["eval_kills"])
        if args.scenario == "defend_the_center" and r.get("eval_kills") is not None:  # the goal counts kills
            out[f"goal {name}: evaluation kills >= {top:g}"] = float(r["eval_kills"] >= top)
        elif r.get("eval_raw") is not None:
            out[f"goal {name}: evaluation >= {top:g}"] = float(r["eval_raw"] >= top)
        alone = rows.get(COLLECT[0] if name == "dqn" else COLLECT[1])
        if alone and alone["decisions_per_s_running"]:
            out[f"{name} collection / collection alone (goal >= 0.7)"] = (r["decisions_per_s_running"]
                                                                          / alone["decisions_per_s_running"])
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", choices=sorted(SCENARIOS), default="basic")
    ap.add_argument("--seconds", type=float, default=300.0, help="wall time each system gets (default 300)")
    ap.add_argument("--systems", nargs="+", default=["dqn", "a3c", "sf"], choices=["dqn", "a3c", *COLLECT, "sf"])
    ap.add_argument("--workers", type=int, default=2, help="actor processes (doomfleet) / workers (sf) (default 2)")
    ap.add_argument("--sf-envs", type=int, default=4, help="Sample Factory envs per worker (default 4)")
    ap.add_argument("--sf-python", default="", help="a Python with sample-factory installed; sf is skipped without")
    ap.add_argument("--episodes", type=int, default=100, help="evaluation episodes of doomfleet's final policy (default 100)")
    ap.add_argument("--collect-seconds", type=float, default=60.0, help="wall time of the collect system (default 60)")
    ap.add_argument("--train-args", default="", metavar="FLAGS",
                    help="more `doomfleet train` flags for doomfleet's systems, after the preset's, "
                         "e.g. \"--a3c.normalize_input false\"")
    ap.add_argument("--port", type=int, default=47600)
    ap.add_argument("--out", default="", help="folder for logs, runs and the plot (default: a new temporary folder)")
    args = ap.parse_args()
    out = args.out or tempfile.mkdtemp(prefix="race-")
    os.makedirs(out, exist_ok=True)
    results = {}
    for system in args.systems:
        if system == "sf" and not args.sf_python:
            print("sf skipped: no --sf-python", file=sys.stderr)
            continue
        seconds = args.collect_seconds if system in COLLECT else args.seconds
        print(f"race: {system} on {args.scenario} for {seconds:g} s ...", file=sys.stderr, flush=True)
        if system == "sf":
            results[system] = run_sf(args, out)
        elif system in COLLECT:
            results[system] = run_doomfleet(system, argparse.Namespace(**{**vars(args), "seconds": seconds}), out)
        else:
            results[system] = run_doomfleet(system, args, out)
    rows = {k: v["row"] for k, v in results.items()}
    json.dump({k: v["curve"] for k, v in results.items()}, open(os.path.join(out, "curves.json"), "w"))
    plot(results, args, os.path.join(out, "curves.png"))
    report(f"race on {args.scenario}, {args.seconds:g} s each (seconds to each mean raw training reward)",
           list(rows.values()), goals(rows, args))
    print(f"curves: {os.path.join(out, 'curves.png')}")


if __name__ == "__main__":
    main()
