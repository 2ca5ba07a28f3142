"""Transition audits: what actors sent, checked against what the learner's replay memory holds.

An actor run with an audit folder (`doomfleet actor --audit-dir DIR`) appends one fixed-size
record per transition it sends, before it sends it: the episode stream's id, the step, and a
digest of the transition (state stack, action, reward, terminal, truncated, next stack). A
replay snapshot (`--dqn.replay_snapshot true`) keeps each transition's origin, (episode id,
step), so `check_replay` can rebuild every stored transition from the snapshot's frames and
compare it with the record of the step it claims to be. A transition mixed up with another
actor's, stitched across episodes or damaged in transit fails that comparison.

Records are written with one `write` per chunk on an O_APPEND file: a SIGKILLed actor leaves
at most one torn record at the end, which the reader drops.
"""
from __future__ import annotations

import hashlib
import os
import struct

import numpy as np

from common.replay_format import ReplayCounters, snapshot_frames

RECORD = np.dtype([("episode", "<u8"), ("step", "<u4"), ("flags", "<u4"), ("digest", "V16")])
TERMINAL, TRUNCATED = 1, 2
_TAIL = struct.Struct("<qf??")


def digest(state: np.ndarray, action: int, reward: float, terminal: bool, truncated: bool,
           next_state: np.ndarray) -> bytes:
    """16 bytes that change with any pixel, the action, the reward (as float32) or the flags."""
    h = hashlib.blake2b(digest_size=16)
    h.update(np.ascontiguousarray(state, np.uint8).tobytes())
    h.update(np.ascontiguousarray(next_state, np.uint8).tobytes())
    h.update(_TAIL.pack(int(action), float(np.float32(reward)), bool(terminal), bool(truncated)))
    return h.digest()


class AuditLog:
    """One actor's audit file."""

    def __init__(self, folder: str, actor_id: str):
        os.makedirs(folder, exist_ok=True)
        self.path = os.path.join(folder, f"{actor_id}.audit")
        self.fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        self.pending: list = []

    def record(self, episode: int, step: int, state, action, reward, terminal, truncated, next_state) -> None:
        flags = TERMINAL * bool(terminal) | TRUNCATED * bool(truncated)
        self.pending.append((episode, step, flags, digest(state, action, reward, terminal, truncated, next_state)))

    def flush(self) -> None:
        """Write the pending records (call it before the chunk that holds them is sent)."""
        if self.pending:
            os.write(self.fd, np.array(self.pending, RECORD).tobytes())
            self.pending = []

    def discard(self) -> None:
        self.pending = []

    def close(self) -> None:
        os.close(self.fd)


def read_audits(folder: str) -> dict:
    """{(episode, step): (flags, digest)} over every audit file in the folder."""
    out: dict = {}
    for name in sorted(os.listdir(folder)):
        if not name.endswith(".audit"):
            continue
        with open(os.path.join(folder, name), "rb") as fh:
            data = fh.read()
        recs = np.frombuffer(data[:len(data) - len(data) % RECORD.itemsize], RECORD)
        for e, s, f, d in zip(recs["episode"].tolist(), recs["step"].tolist(), recs["flags"].tolist(),
                              recs["digest"]):
            out[(e, s)] = (f, bytes(d))
    return out


def check_replay(snapshot: dict, audits: dict) -> dict:
    """Compare every transition of a replay snapshot (ReplayMemory.snapshot(), or its npz) with
    the actors' audit records. Returns counts:

    - checked: transitions whose frames are still in the ring; expired: the others
    - matched: equal to the record of their (episode, step)
    - corrupted: a record exists but differs (mixed-up, stitched or damaged transition)
    - foreign: no actor recorded that (episode, step): accepted from something that is not an
      audited actor
    - duplicated: (episode, step) held more than once
    - holes: steps missing between two held steps of one episode (lost from the middle)
    - episodes: episode streams held
    - unheld_tail: recorded steps after the last held step of a held episode, and
      unheld_episodes: recorded episodes of which nothing is held. Both are what was in flight
      (or not yet acknowledged) when an actor or the learner died: a stream loses its end only.

    A snapshot whose layout does not fit its counters raises ValueError.
    """
    c = ReplayCounters.of(snapshot)
    next_frame_id, size, frame_capacity = c.next_frame_id, c.size, c.frame_capacity
    try:
        frames = snapshot_frames(snapshot)  # unpacked, if the memory was compressed
    except KeyError as e:
        raise ValueError(f"the snapshot lacks {e} (neither raw nor packed frames)") from None
    _check_layout(snapshot, c, frames)
    oldest = next_frame_id - frame_capacity
    out = dict(transitions=size, checked=0, expired=0, matched=0, corrupted=0, foreign=0, duplicated=0,
               holes=0, episodes=0, unheld_tail=0, unheld_episodes=0)
    held: dict = {}
    origins = np.asarray(snapshot["origins"])
    for i in range(size):
        ep, step = int(origins[i, 0]), int(origins[i, 1])
        held.setdefault(ep, []).append(step)
        sid, nid = snapshot["state_ids"][i], snapshot["next_ids"][i]
        if sid.min() < oldest or nid.min() < oldest:
            out["expired"] += 1
            continue
        out["checked"] += 1
        rec = audits.get((ep, step))
        if rec is None:
            out["foreign"] += 1
            continue
        term, trunc = bool(snapshot["terminals"][i]), bool(snapshot["truncations"][i])
        d = digest(frames[sid % frame_capacity], int(snapshot["actions"][i]), float(snapshot["rewards"][i]),
                   term, trunc, frames[nid % frame_capacity])
        flags = TERMINAL * term | TRUNCATED * trunc
        if rec == (flags, d):
            out["matched"] += 1
        else:
            out["corrupted"] += 1
    out["episodes"] = len(held)
    last_held = {}
    for ep, steps in held.items():
        s = np.sort(np.asarray(steps))
        out["duplicated"] += int((np.diff(s) == 0).sum())
        u = np.unique(s)
        out["holes"] += int(u[-1] - u[0] + 1 - len(u))
        last_held[ep] = int(u[-1])
    recorded: set = set()
    for ep, step in audits:
        recorded.add(ep)
        if ep in last_held and step > last_held[ep]:
            out["unheld_tail"] += 1
    out["unheld_episodes"] = len(recorded - set(last_held))
    return out


def _check_layout(snapshot: dict, c: ReplayCounters, frames: np.ndarray) -> None:
    """ValueError unless the arrays check_replay reads are there, one row per transition, and
    every frame id is one the ring was written with."""
    if frames.ndim != 3 or frames.shape[0] != min(c.next_frame_id, c.frame_capacity):
        raise ValueError(f"frames of shape {frames.shape} for counters {c}")
    for k in ("state_ids", "next_ids", "origins", "actions", "rewards", "terminals", "truncations"):
        if k not in snapshot:
            raise ValueError(f"the snapshot lacks {k}")
        a = np.asarray(snapshot[k])
        want = (c.size, c.history) if k.endswith("_ids") else (c.size, 2) if k == "origins" else (c.size,)
        if a.shape != want:
            raise ValueError(f"{k} of shape {a.shape}, not {want}")
        if k.endswith("_ids") and c.size and (a.min() < 0 or a.max() >= c.next_frame_id):
            raise ValueError(f"{k} outside the frames written")
