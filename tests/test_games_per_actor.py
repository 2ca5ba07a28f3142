"""--run.games_per_actor: one actor process plays several games side by side, each its own
episode stream on the wire. The replay memory is checked transition by transition against what
each game recorded sending (--audit-dir): nothing of one game's episode is stitched onto
another's, nothing is lost from the middle of an episode, and the learner refuses no chunk."""
import glob
import os
import sys

import numpy as np
from procs import learner_and_actors_to_the_end, metrics_rows

from common.audit import RECORD, check_replay, read_audits
from common.checkpoint import replay_snapshot

GAMES = 3


def episodes_of(path: str) -> set:
    with open(path, "rb") as fh:
        data = fh.read()
    return set(np.frombuffer(data[:len(data) - len(data) % RECORD.itemsize], RECORD)["episode"].tolist())


def run_to_the_end(root: str, port: int, learner_flags: list, actor_flags: list) -> tuple:
    """A learner of GAMES games per actor and one actor process, to the end of the budget: the
    run directory and its last metrics row, after checking that nothing was refused."""
    learner = [sys.executable, "-m", "learner", "--env.scenario", "basic", "--env.max_episode_frames", "0",
               "--env.frame_skip", "4", "--env.action_repeat", "1", "--env.history", "4", *learner_flags,
               "--run.games_per_actor", str(GAMES), "--run.evaluate", "false", "--run.progress_interval_s", "0.5",
               "--run.run_root", root, "--service.port", str(port)]
    actor = [sys.executable, "-m", "actor", "--learner", f"tcp://127.0.0.1:{port}", "--workers", "1", *actor_flags]
    (code, out), (actor_code, actor_out) = learner_and_actors_to_the_end(learner, actor, timeout=240)
    assert code == 0 and actor_code == 0, out[-3000:] + actor_out[-3000:]
    assert f"{GAMES} games" in actor_out, actor_out[-2000:]
    (run_dir,) = glob.glob(os.path.join(root, "*"))
    last = metrics_rows(run_dir)[-1]
    assert last.get("wire/rejected", 0) == 0, {k: v for k, v in last.items() if k.startswith("rejected")}
    return run_dir, last


def test_an_actor_of_three_games_streams_three_clean_episode_streams(tmp_path, base_port):
    """...into a prioritized replay of packed frames, every transition at the priority its actor
    computed (Ape-X), whose snapshot the audit reads unpacked."""
    audit = str(tmp_path / "audit")
    run_dir, last = run_to_the_end(str(tmp_path / "runs"), base_port,
                                   # a replay ratio of 0.1: what is checked is the replay's content and its
                                   # priorities' counts; ~130 prioritized updates still show it trains on them
                                   ["--dqn.learning_starts", "200", "--dqn.batch_size", "16",
                                    "--dqn.replay_ratio", "0.1", "--dqn.replay_snapshot", "true",
                                    "--dqn.epsilon_anneal_frames", "1000",
                                    "--run.total_observations", "1500", "--dqn.replay_compress", "zlib",
                                    "--dqn.prioritized", "true", "--dqn.actor_priorities", "true"],
                                   ["--audit-dir", audit])
    assert last["run/updates"] > 0 and last["replay/priorities_refused"] == 0, last
    assert last["replay/priorities_from_actors"] >= 1500, last  # each came with its actor's (none refused: above)
    assert len(os.listdir(audit)) == GAMES  # one record file per game of the one actor process
    snap = replay_snapshot(os.path.join(run_dir, "checkpoints"))
    assert "frames" not in snap and "frame_blocks" in snap and "priorities" in snap  # packed, with priorities
    report = check_replay(snap, read_audits(audit))
    assert report["transitions"] >= 1500 and report["checked"] == report["transitions"], report
    assert report["matched"] == report["checked"], report
    assert report["corrupted"] == report["foreign"] == report["duplicated"] == report["holes"] == 0, report
    # every game's episodes reached the replay memory
    held = set(snap["origins"][:, 0].tolist())
    per_game = [episodes_of(os.path.join(audit, f)) for f in sorted(os.listdir(audit))]
    assert all(held & episodes for episodes in per_game), [len(held & e) for e in per_game]


def test_an_a3c_actor_of_three_games_is_learned_from_without_a_refused_rollout(tmp_path, base_port):
    """The recurrent policy's three state rows, one per game: every rollout continues its own
    game's stream and is applied."""
    _, last = run_to_the_end(str(tmp_path / "runs"), base_port,
                             ["--run.algo", "a3c", "--a3c.rollout_steps", "8", "--a3c.batch_rollouts", "4",
                              "--a3c.lstm_size", "32", "--a3c.correction", "vtrace", "--run.total_observations",
                              "2000"], [])
    assert last["run/observations"] >= 2000 and last["run/updates"] >= 2000 // (8 * 4) // 2, last
    assert last["run/episodes"] > 0 and last["experience/rollouts_dropped_for_lag"] == 0
