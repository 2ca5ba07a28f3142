"""Env frames/s of the whole pipeline (ViZDoom, preprocessing, encoding, ZeroMQ, decoding,
replay insert) with N actor processes, beside a bare ViZDoom loop in N processes, with the
learner's training off and on, and with --env.grayscale engine; wire bytes per frame; learner
updates/s beside a bare torch loop.

    python tests/bench/bench_pipeline.py --workers 2 --seconds 30

With --algo a3c: frames/s of LSTM-A3C collection (actors sampling their LSTM policy, the
learner applying every rollout) with N actors beside the bare loop, and the rollouts/s the
learner applies, one rollout per update (the thesis) and in batches of --batch-rollouts; then
the learner's update alone, recomputed step by step (exact) beside one pass over all frames.

    python tests/bench/bench_pipeline.py --algo a3c --workers 2 4 8 16 --seconds 20

With --intake: the learner's ingest ceiling, training off, the DeathMatch preset's game
(configs/deathmatch.toml: a frame a decision, as the actors send them), with N actors and the
chunks decoded in the loop (--service.decode_threads 0) beside 1 and 2 decoder threads.

    python tests/bench/bench_pipeline.py --intake --workers 1 2 4 --decode-threads 0 1 2 --seconds 20

With --preset FILE: that preset's collection with its learning on beside collection alone
(learning never starting), with N actors: the ratio a GPU learner is meant to hold at 0.9.

    python tests/bench/bench_pipeline.py --preset configs/basic_gpu.toml --device cuda --workers 15 --seconds 30
"""
from __future__ import annotations

import argparse
import glob
import json
import multiprocessing as mp
import os
import queue
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from harness import report  # noqa: E402


def _bare_worker(cpu, seconds, out):
    import vizdoom as vzd

    from actor.env import THESIS_BUTTONS

    if cpu is not None:
        os.sched_setaffinity(0, {cpu})
    g = vzd.DoomGame()
    g.load_config(os.path.join(vzd.scenarios_path, "deathmatch.cfg"))
    g.set_window_visible(False)
    g.set_sound_enabled(False)
    g.set_screen_resolution(vzd.ScreenResolution.RES_160X120)
    g.set_screen_format(vzd.ScreenFormat.CRCGCB)  # as the actors render
    g.set_available_buttons([getattr(vzd.Button, b) for b in THESIS_BUTTONS])
    g.init()
    rng = np.random.default_rng(cpu or 0)
    acts = np.eye(7).tolist()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        if g.is_episode_finished():
            g.new_episode()
        a = acts[rng.integers(7)]
        for _ in range(6):  # the thesis's action repeat, same as the actors
            g.make_action(a, 1)
            n += 1
            if g.is_episode_finished():
                break
            g.get_state().screen_buffer
    out.put(n / (time.perf_counter() - t0))
    g.close()


def bare_loop(workers: int, seconds: float, pin: bool) -> float:
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    cores = sorted(os.sched_getaffinity(0))
    procs = [ctx.Process(target=_bare_worker, args=(cores[i % len(cores)] if pin else None, seconds, q))
             for i in range(workers)]
    for p in procs:
        p.start()
    try:  # a game that fails to start (ViZDoom can, when several start at once) must not hang the bench
        total = sum(q.get(timeout=seconds + 120) for _ in procs)
    except queue.Empty:
        raise RuntimeError(f"a bare ViZDoom loop gave no result (exit codes {[p.exitcode for p in procs]})") from None
    for p in procs:
        p.join()
    return total


def _rows(run_dir: str) -> list:
    try:
        with open(os.path.join(run_dir, "metrics.jsonl")) as f:
            return [json.loads(line) for line in f if line.endswith("\n")]
    except FileNotFoundError:
        return []


LEARNER_FLAGS: list = []  # given to every learner started here (--device: --run.device)


def pipeline(workers: int, seconds: float, train: bool, port: int, warmup: float = 8.0, extra=()) -> dict:
    """Start `doomfleet train`, wait until every actor has registered and `warmup` seconds more
    have passed (16 actors starting torch and a game each take a while on 2 cores), then
    measure `seconds` from the learner's own metrics rows."""
    root = tempfile.mkdtemp(prefix="bench-pipeline-")
    flags = ["--run.total_observations", "100000000", "--run.progress_interval_s", "1",
             "--run.checkpoint_interval_s", "100000", "--service.port", str(port), "--run.run_root", root,
             "--dqn.replay_ratio", "0", "--dqn.learning_starts", "500" if train else "1000000000",
             "--workers", str(workers), *LEARNER_FLAGS, *extra]
    p = subprocess.Popen([sys.executable, "-m", "doomfleet.cli", "train", *flags],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.time() + 300
        ready = None
        while ready is None and time.time() < deadline:
            time.sleep(1)
            dirs = glob.glob(os.path.join(root, "*"))
            rows = _rows(dirs[0]) if dirs else []
            ready = next((r["time/elapsed_s"] for r in rows if r.get("actors/live", 0) >= workers), None)
        if ready is None:
            raise RuntimeError(f"{workers} actors did not all register within 300 s")
        time.sleep(warmup + seconds)
    finally:
        p.send_signal(signal.SIGINT)
        p.wait(120)
    (run_dir,) = glob.glob(os.path.join(root, "*"))
    rows = [r for r in _rows(run_dir) if r["time/elapsed_s"] >= ready + warmup][:-1]  # drop the final (partial) row
    a, b = rows[0], rows[-1]
    dt = b["time/elapsed_s"] - a["time/elapsed_s"]
    frames = b["run/frames"] - a["run/frames"]
    return {"frames_per_s": frames / dt, "updates_per_s": (b["run/updates"] - a["run/updates"]) / dt,
            "wire_bytes_per_frame": (b["wire/experience_bytes"] - a["wire/experience_bytes"]) / max(frames, 1)}


def _bare_torch_step():
    import torch

    from learner.algos.dqn.networks import QNetwork

    online, target = QNetwork("mnih2013", 6, 60, 80, 7), QNetwork("mnih2013", 6, 60, 80, 7)
    opt = torch.optim.RMSprop(online.parameters(), lr=2e-5, alpha=0.99)
    s = torch.randint(0, 255, (64, 6, 60, 80), dtype=torch.uint8)
    a = torch.randint(0, 7, (64,))

    def step():
        with torch.no_grad():
            y = target(s).max(1).values
        loss = ((online(s).gather(1, a[:, None]).squeeze(1) - y) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()

    return step


def _learner_step():
    """The learner's own update path: replay sampling, the DQN update, clipping, target sync."""
    from common.config import Config
    from learner.algos.dqn.assembler import Assembler
    from learner.algos.dqn.replay import ReplayMemory
    from learner.algos.dqn.trainer import DQN
    from learner.gate import Gate, Rules
    from protos import decode, encode
    from protos.experience import ObsSpec

    dqn = DQN(Config(), {"arch": "mnih2013", "history": 6, "height": 60, "width": 80, "n_actions": 7})
    replay = ReplayMemory(10_000, 6, (60, 80), 6)
    spec = ObsSpec(60, 80, 6, 6, 7)
    gate, asm = Gate(Rules(spec, steps_per_message=100, action_repeat=6)), Assembler(replay, spec)
    rng = np.random.default_rng(0)
    for e in range(20):
        n = 100
        meta = {"actor_id": "a", "episode_id": e, "seq": 0, "first": True, "terminal": False, "truncated": True,
                "n_steps": n, "policy_version": 0, "chunk": e}
        gate.through(decode(encode("experience", meta, {
            "frames": rng.integers(0, 255, (6 + 6 * n, 60, 80), dtype=np.uint8),
            "actions": rng.integers(0, 7, n).astype(np.int32),
            "rewards": np.zeros(n, np.float32), "raw_rewards": np.zeros(n, np.float32)})), asm.add)
    return lambda: dqn.update(replay.sample(64), 0)


def updates_side_by_side(seconds: float, rounds: int = 6) -> tuple[float, float]:
    """Updates/s of both, measured in alternating rounds so machine noise hits both alike."""
    import torch

    torch.set_num_threads(1)
    steps = {"bare": _bare_torch_step(), "learner": _learner_step()}
    counts, times = {k: 0 for k in steps}, {k: 0.0 for k in steps}
    for _ in range(rounds):
        for k, step in steps.items():
            t0 = time.perf_counter()
            while time.perf_counter() - t0 < seconds / rounds:
                step()
                counts[k] += 1
            times[k] += time.perf_counter() - t0
    return counts["bare"] / times["bare"], counts["learner"] / times["learner"]


def a3c_updates_side_by_side(seconds: float, batch: int, rounds: int = 4) -> list:
    """The learner's A3C update (5-step rollouts, thesis network, LSTM 256) recomputed one time
    step at a time (--a3c.exact_recompute true) beside one pass over all frames, for 1 and
    `batch` rollouts per update, in alternating rounds on 1 torch thread."""
    import torch

    from learner.algos.a3c.config import A3CConfig
    from learner.algos.a3c.rollouts import RolloutAssembler
    from learner.algos.a3c.trainer import A3C
    from learner.gate import BASE_ARRAYS, Gate, Rules
    from protos import decode, encode
    from protos.experience import ObsSpec

    torch.set_num_threads(1)
    net = {"arch": "mnih2013", "history": 6, "height": 60, "width": 80, "n_actions": 7}
    spec = ObsSpec(60, 80, 6, 6, 7, 1, 256)
    gate = Gate(Rules(spec, BASE_ARRAYS + ("behaviour_logp", "lstm_h", "lstm_c"), steps_per_message=5, action_repeat=6))
    asm = RolloutAssembler(spec)
    rng = np.random.default_rng(0)
    rollouts = []
    for i in range(batch):
        meta = {"actor_id": f"a{i}", "episode_id": i, "seq": 0, "first": True, "terminal": False,
                "truncated": False, "n_steps": 5, "policy_version": 0, "chunk": i}
        rollouts.append(gate.through(decode(encode("experience", meta, {
            "frames": rng.integers(0, 255, (6 + 6 * 5, 60, 80), dtype=np.uint8),
            "actions": rng.integers(0, 7, 5).astype(np.int32), "rewards": np.zeros(5, np.float32),
            "raw_rewards": np.zeros(5, np.float32), "behaviour_logp": np.full(5, -1.9, np.float32),
            "lstm_h": np.zeros((1, 256), np.float32), "lstm_c": np.zeros((1, 256), np.float32)})), asm.add))
    learners = {exact: A3C(A3CConfig(exact_recompute=exact), net, budget=10**9) for exact in (True, False)}
    rows = []
    for b in (1, batch):
        counts, times = {e: 0 for e in learners}, {e: 0.0 for e in learners}
        for _ in range(rounds):
            for exact, a3c in learners.items():
                t0 = time.perf_counter()
                while time.perf_counter() - t0 < seconds / rounds / 2:
                    a3c.update(rollouts[:b], 0)
                    counts[exact] += 1
                times[exact] += time.perf_counter() - t0
        slow, fast = counts[True] / times[True] * b, counts[False] / times[False] * b
        rows.append({"rollouts_per_update": b, "exact_rollouts_per_s": slow, "one_pass_rollouts_per_s": fast,
                     "one_pass/exact": fast / slow})
    return rows


def a3c_collection(workers: list, seconds: float, port: int, batch: int) -> None:
    rows = []
    for n in workers:
        bare = bare_loop(n, seconds, pin=True)
        row = {"actors": n, "bare_pinned_fps": bare}
        for b in (1, batch):
            r = pipeline(n, seconds, True, port, extra=("--run.algo", "a3c", "--a3c.batch_rollouts", str(b)))
            row[f"fps_batch{b}"] = r["frames_per_s"]
            row[f"ratio_batch{b}"] = r["frames_per_s"] / bare
            row[f"updates_per_s_batch{b}"] = r["updates_per_s"]
            row[f"rollouts_per_s_batch{b}"] = r["updates_per_s"] * b
        rows.append(row)
    report(f"LSTM-A3C collection frames/s (deathmatch, thesis preprocessing, 5-step rollouts; "
           f"batch 1 vs {batch} rollouts per update)", rows)
    report("learner A3C updates, one time step at a time (exact) vs one pass (1 torch thread, alternating rounds)",
           a3c_updates_side_by_side(seconds, batch))


def intake_ceiling(workers: list, threads: list, seconds: float, port: int) -> None:
    preset = os.path.join(os.path.dirname(__file__), "..", "..", "configs", "deathmatch.toml")
    rows = []
    for n in workers:
        row = {"actors": n}
        for k in threads:
            r = pipeline(n, seconds, train=False, port=port,
                         extra=("--config", preset, "--service.decode_threads", str(k), "--run.evaluate", "false"))
            row[f"fps_threads{k}"] = r["frames_per_s"]
            row[f"MB_per_s_threads{k}"] = r["frames_per_s"] * r["wire_bytes_per_frame"] / 1e6
        rows.append(row)
    base = threads[0]
    ratios = {f"{n['actors']} actors: {k} threads / {base}": n[f"fps_threads{k}"] / n[f"fps_threads{base}"]
              for n in rows for k in threads[1:]}
    report("the learner's ingest ceiling, training off (deathmatch preset's game), by decoder threads", rows, ratios)


def preset_ratio(preset: str, workers: list, seconds: float, port: int) -> None:
    """Collection with learning ÷ collection alone for a preset (its own algorithm; learning
    kept from starting by a learning_starts beyond the run for the second)."""
    from common.config import load_toml

    from common.config import Config, merge

    cfg = Config()
    merge(cfg, load_toml(preset), f"{preset}: ")
    algo, d = cfg.run.algo, cfg.dqn
    never = ("--a3c.learning_starts" if algo == "a3c" else "--dqn.learning_starts", "1000000000")
    rows = []
    for n in workers:  # the preset's own pace and start (pipeline() sets DQN's for its own table)
        common = ("--config", preset, "--run.evaluate", "false", "--dqn.replay_ratio", str(d.replay_ratio),
                  "--dqn.learning_starts", str(d.learning_starts))
        on = pipeline(n, seconds, train=True, port=port, extra=common)
        off = pipeline(n, seconds, train=False, port=port, extra=(*common, *never))
        rows.append({"preset": os.path.basename(preset), "actors": n, "fps_learning": on["frames_per_s"],
                     "fps_alone": off["frames_per_s"], "learning/alone": on["frames_per_s"] / off["frames_per_s"],
                     "updates_per_s": on["updates_per_s"]})
    report(f"collection with learning beside collection alone ({os.path.basename(preset)})", rows)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workers", type=int, nargs="+", default=[2])
    ap.add_argument("--seconds", type=float, default=30)
    ap.add_argument("--port", type=int, default=47100)
    ap.add_argument("--algo", choices=["dqn", "a3c"], default="dqn")
    ap.add_argument("--batch-rollouts", type=int, default=16, help="A3C: the batched setting beside batch 1")
    ap.add_argument("--intake", action="store_true", help="the ingest ceiling by decoder threads (training off)")
    ap.add_argument("--decode-threads", type=int, nargs="+", default=[0, 1, 2], help="with --intake: the settings compared")
    ap.add_argument("--preset", default="", help="a preset's collection with its learning beside collection alone")
    ap.add_argument("--device", default="cpu", help="the learners' --run.device (default cpu; cuda on a GPU host)")
    args = ap.parse_args()
    LEARNER_FLAGS[:] = ["--run.device", args.device]
    if args.preset:
        return preset_ratio(args.preset, args.workers, args.seconds, args.port)
    if args.intake:
        return intake_ceiling(args.workers, args.decode_threads, args.seconds, args.port)
    if args.algo == "a3c":
        return a3c_collection(args.workers, args.seconds, args.port, args.batch_rollouts)
    rows = []
    for n in args.workers:
        bare_pinned = bare_loop(n, args.seconds, pin=True)
        bare_free = bare_loop(n, args.seconds, pin=False)
        off = pipeline(n, args.seconds, train=False, port=args.port)
        on = pipeline(n, args.seconds, train=True, port=args.port)
        gray = pipeline(n, args.seconds, train=False, port=args.port, extra=("--env.grayscale", "engine"))
        rows.append({"workers": n, "bare_unpinned_fps": bare_free, "bare_pinned_fps": bare_pinned,
                     "pipeline_fps_train_off": off["frames_per_s"], "pipeline_fps_train_on": on["frames_per_s"],
                     "pipeline_fps_engine_gray_off": gray["frames_per_s"],
                     "ratio_off": off["frames_per_s"] / bare_pinned, "ratio_on": on["frames_per_s"] / bare_pinned,
                     "ratio_engine_gray_off": gray["frames_per_s"] / bare_pinned,
                     "wire_bytes_per_frame": off["wire_bytes_per_frame"], "updates_per_s_train_on": on["updates_per_s"]})
    report("pipeline frames/s (deathmatch, thesis preprocessing)", rows)
    bare_u, ours_u = updates_side_by_side(args.seconds)
    report("learner updates/s (batch 64, mnih2013, 6x60x80, 1 torch thread, alternating rounds)",
           [{"bare_torch_updates_per_s": bare_u, "learner_updates_per_s": ours_u}],
           {"learner/bare": ours_u / bare_u})


if __name__ == "__main__":
    main()
