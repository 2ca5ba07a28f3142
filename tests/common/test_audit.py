"""The transition audit: what an actor records matches what the learner's Assembler stores, and
the checker notices a damaged, stitched, foreign, duplicated or missing transition."""
import collections
import json
import sys

import numpy as np
import pytest
from conftest import run_cmd

from common import checkpoint
from common.audit import RECORD, AuditLog, check_replay, digest, read_audits
from feeding import Fed
from learner.algos.dqn.assembler import Assembler
from learner.algos.dqn.replay import ReplayMemory
from protos import decode, encode
from protos.experience import ObsSpec

SPEC = ObsSpec(12, 16, 4, 2, 3)  # history 4, two new frames per step


def play(audit, rng, actor_id, episode, steps, chunk_steps=3, terminal=True):
    """An actor's stream as worker.py packs it: chunks for the learner, records for the audit."""
    h, k = SPEC.history, SPEC.frames_per_step
    stack = collections.deque(rng.integers(0, 255, (h, SPEC.height, SPEC.width), dtype=np.uint8), maxlen=h)
    frames, acts, rews, seq, out = [np.stack(stack)], [], [], 0, []
    for t in range(steps):
        state = np.stack(stack)
        a, r = int(rng.integers(SPEC.n_actions)), float(rng.choice([-1.0, 0.0, 1.0]))
        last = t == steps - 1
        term = terminal and last
        if not term:
            new = rng.integers(0, 255, (k, SPEC.height, SPEC.width), dtype=np.uint8)
            stack.extend(new)
            frames.append(new)
        audit.record(episode, t, state, a, r, term, (not terminal) and last, state if term else np.stack(stack))
        acts.append(a)
        rews.append(r)
        if last or len(acts) == chunk_steps:
            meta = {"actor_id": actor_id, "episode_id": episode, "seq": seq, "first": seq == 0, "terminal": term,
                    "truncated": (not terminal) and last, "n_steps": len(acts), "policy_version": 0, "chunk": seq}
            audit.flush()
            out.append(encode("experience", meta, {
                "frames": np.concatenate(frames) if frames else np.zeros((0, SPEC.height, SPEC.width), np.uint8),
                "actions": np.asarray(acts, np.int32),
                "rewards": np.asarray(rews, np.float32), "raw_rewards": np.asarray(rews, np.float32)}))
            frames, acts, rews, seq = [], [], [], seq + 1
    return out


@pytest.fixture
def filled(tmp_path):
    rng = np.random.default_rng(3)
    replay = ReplayMemory(1000, SPEC.history, (SPEC.height, SPEC.width), SPEC.frames_per_step)
    asm = Fed(Assembler(replay, SPEC), SPEC)
    a, b = AuditLog(str(tmp_path), "actor-a"), AuditLog(str(tmp_path), "actor-b")
    # actor-a plays two episodes, one after the other; actor-b's chunks arrive between theirs
    streams = [play(a, rng, "actor-a", 11, 10) + play(a, rng, "actor-a", 33, 5),
               play(b, rng, "actor-b", 22, 7, terminal=False)]
    for chunks in zip(*[s + [None] * (6 - len(s)) for s in streams]):
        for c in chunks:
            if c is not None:
                asm.add(decode(c))
    a.close()
    b.close()
    return replay.snapshot(), read_audits(str(tmp_path)), tmp_path


def test_an_honest_replay_matches_every_record(filled):
    snap, audits, _ = filled
    r = check_replay(snap, audits)
    assert r["transitions"] == r["checked"] == r["matched"] == 22 and r["episodes"] == 3
    assert r["corrupted"] == r["foreign"] == r["holes"] == r["duplicated"] == r["unheld_tail"] == 0


def test_a_changed_pixel_reward_or_flag_is_corrupted(filled):
    snap, audits, _ = filled
    for change in ("pixel", "reward", "terminal", "stitch"):
        s = {k: v.copy() for k, v in snap.items()}
        if change == "pixel":
            s["frames"][s["next_ids"][5, -1]] ^= 1
        elif change == "reward":
            s["rewards"][3] += 1
        elif change == "terminal":
            s["terminals"][2] = True
        else:  # a state made of another episode's frames
            s["state_ids"][4] = s["state_ids"][20]
        assert check_replay(s, audits)["corrupted"] >= 1, change


def held_only(snap, keep):
    """The snapshot holding only the transitions in `keep`: its frames, and its counters but `size`, unchanged."""
    s = {k: (v[keep] if np.ndim(v) and k != "frames" else v) for k, v in snap.items()}
    s["counters/size"] = np.array(len(keep), np.int64)
    return s


def test_foreign_duplicated_and_missing_transitions_are_counted(filled):
    snap, audits, _ = filled
    s = {k: v.copy() for k, v in snap.items()}
    s["origins"][0] = (999, 0)
    assert check_replay(s, audits)["foreign"] == 1
    s = {k: v.copy() for k, v in snap.items()}
    s["origins"][1] = s["origins"][0]
    r = check_replay(s, audits)
    assert r["duplicated"] == 1 and r["corrupted"] == 1
    keep = np.flatnonzero(~((snap["origins"][:, 0] == 11) & (snap["origins"][:, 1] == 4)))  # step 4 of 0..9
    s = held_only(snap, keep)
    r = check_replay(s, audits)
    assert r["holes"] == 1 and r["matched"] == 21
    keep = np.flatnonzero(~((snap["origins"][:, 0] == 11) & (snap["origins"][:, 1] >= 8)))  # its end lost
    s = held_only(snap, keep)
    r = check_replay(s, audits)
    assert r["holes"] == 0 and r["unheld_tail"] == 2


def old_layout(snap):
    """The snapshot as the code before named counters wrote it: one positional int64 "counters"."""
    order = ("next_frame_id", "size", "cursor", "added", "capacity", "frame_capacity", "history")
    old = {k: v for k, v in snap.items() if not k.startswith("counters/")}
    return dict(old, counters=np.array([snap["counters/" + k] for k in order], np.int64))


@pytest.mark.parametrize("layout", ["named", "positional", "negative", "unknown"])
def test_the_audit_command_reads_either_counters_layout_and_refuses_malformed_ones(filled, layout):
    snap, audits, folder = filled
    arrays = {"named": snap, "positional": old_layout(snap),
              "negative": dict(snap, **{"counters/size": np.array(-3, np.int64)}),
              "unknown": dict(snap, **{"counters/epoch": np.array(1, np.int64)})}[layout]
    ckpt = folder / "run" / "checkpoints"
    ckpt.mkdir(parents=True)
    sha = checkpoint.save_arrays(str(ckpt), "replay_ckpt_final.npz", arrays)
    checkpoint.save(str(ckpt), "ckpt_final.pt", {"replay_snapshot": {"file": "replay_ckpt_final.npz", "sha256": sha}})
    r = run_cmd([sys.executable, "-m", "doomfleet.cli", "audit", str(folder / "run"), str(folder), "--json"],
                timeout=120)
    if layout in ("named", "positional"):
        assert r.returncode == 0 and json.loads(r.stdout) == check_replay(snap, audits), r.stderr
        assert json.loads(r.stdout)["matched"] == 22
    else:
        assert r.returncode == 2 and "malformed" in r.stderr and "Traceback" not in r.stderr, r.stderr
        assert ("counter size is -3" if layout == "negative" else "unknown counters: epoch") in r.stderr, r.stderr


def test_a_malformed_snapshot_is_a_value_error(filled):
    snap, audits, _ = filled
    for damage in ({"origins": snap["origins"][:-1]}, {"state_ids": snap["state_ids"] + 10_000},
                   {"counters/history": np.array(2, np.int64)}):
        with pytest.raises(ValueError):
            check_replay(dict(snap, **damage), audits)
    with pytest.raises(ValueError, match="lacks"):
        check_replay({k: v for k, v in snap.items() if k != "frames"}, audits)


def test_a_torn_last_record_is_dropped(filled):
    _, audits, folder = filled
    path = folder / "actor-a.audit"
    data = path.read_bytes()
    assert len(data) == 15 * RECORD.itemsize
    path.write_bytes(data[:-5])
    assert len(read_audits(str(folder))) == len(audits) - 1


def test_the_digest_sees_every_field():
    rng = np.random.default_rng(0)
    s, n = rng.integers(0, 255, (2, 4, 12, 16), dtype=np.uint8)
    base = digest(s, 1, 1.0, False, False, n)
    assert base == digest(s.copy(), 1, np.float32(1.0), False, False, n.copy())
    assert len({base, digest(n, 1, 1.0, False, False, s), digest(s, 2, 1.0, False, False, n),
                digest(s, 1, -1.0, False, False, n), digest(s, 1, 1.0, True, False, n),
                digest(s, 1, 1.0, False, True, n)}) == 6
