"""Turns validated experience chunks into replay transitions, one episode stream per actor.

A chunk is applied whole or not at all. A chunk that does not continue its actor's open
episode (lost or reordered message, restarted actor) is rejected and that episode is closed:
no episode is ever stitched onto another.
"""
from __future__ import annotations

import collections
import math
from dataclasses import dataclass

import numpy as np

from learner.replay import ReplayMemory
from protos import Message, ProtocolError
from protos.experience import ObsSpec, check_experience

SUMMARY_KEYS = ("score", "raw_score", "steps", "frames", "kills")


@dataclass
class _Open:
    episode_id: int
    next_seq: int
    tail: np.ndarray  # ids of the newest `history` frames


def episode_summary(meta: dict) -> dict | None:
    raw = meta.get("episode")
    if not isinstance(raw, dict):
        return None
    out = {}
    for k in SUMMARY_KEYS:
        v = raw.get(k)
        if type(v) in (int, float) and math.isfinite(v):
            out[k] = float(v)
    return out


class Assembler:
    def __init__(self, replay: ReplayMemory, spec: ObsSpec, max_open: int = 4096):
        self.replay, self.spec, self.max_open = replay, spec, max_open
        self.open: collections.OrderedDict = collections.OrderedDict()
        self.episodes: list = []  # summaries of finished episodes, drained by the learner

    def add(self, msg: Message) -> int:
        """Insert one chunk; returns the transitions added. Raises ProtocolError on rejection."""
        check_experience(msg, self.spec)
        m, a = msg.meta, msg.arrays
        actor = m["actor_id"]
        h, k = self.spec.history, self.spec.frames_per_step
        if m["first"]:
            if m["seq"] != 0:
                raise ProtocolError("bad_sequence", "first chunk must have seq 0")
            self.open.pop(actor, None)
            state = None
        else:
            state = self.open.get(actor)
            if state is None or state.episode_id != m["episode_id"] or state.next_seq != m["seq"]:
                self.open.pop(actor, None)
                raise ProtocolError("bad_sequence", f"chunk {m['seq']} does not continue an open episode of {actor}")
        ids = self.replay.add_frames(a["frames"])
        pos = 0
        if state is None:
            state = _Open(m["episode_id"], 0, ids[:h].copy())
            pos = h
        n = m["n_steps"]
        for i in range(n):
            last = i == n - 1
            terminal = bool(m["terminal"]) and last
            s = state.tail
            if terminal:
                nxt = s
            else:
                nxt = np.concatenate([s, ids[pos:pos + k]])[-h:]
                pos += k
            self.replay.add(s, int(a["actions"][i]), float(a["rewards"][i]), terminal,
                            bool(m["truncated"]) and last, nxt)
            state.tail = nxt
        if m["terminal"] or m["truncated"]:
            self.open.pop(actor, None)
            summary = episode_summary(m)
            if summary is not None:
                self.episodes.append(summary)
        else:
            state.next_seq = m["seq"] + 1
            self.open[actor] = state
            self.open.move_to_end(actor)
            while len(self.open) > self.max_open:
                self.open.popitem(last=False)
        return n
