"""Turns validated experience chunks into learning data, one episode stream per actor.

A chunk is applied whole or not at all. A chunk that does not continue its actor's open
episode (lost or reordered message, restarted actor) is rejected: no episode is ever stitched
onto another. The open episode still waits for its own next chunk, so a stray or forged chunk
under an actor's id cannot break that actor's honest stream.
"""
from __future__ import annotations

import collections
import math

import numpy as np

from learner.replay import ReplayMemory
from protos import Message, ProtocolError
from protos.experience import ObsSpec, check_experience

SUMMARY_KEYS = ("score", "raw_score", "steps", "frames", "kills")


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


class EpisodeStreams:
    """The open episode of each actor, the chunk expected next, and what the learner keeps of
    it between chunks (its `tail`: the newest `history` frames, or their ids)."""

    def __init__(self, max_open: int = 4096):
        self.max_open = max_open
        # actor -> (episode, seq, tail, steps applied so far)
        self.open: collections.OrderedDict = collections.OrderedDict()
        self.episodes: list = []  # summaries of finished episodes, drained by the learner

    def continuing(self, msg: Message):
        """(tail, step): what the chunk continues from and the episode step its first
        transition is, or (None, 0) for an episode's first chunk. Raises ProtocolError if the
        chunk does not continue it (the open episode is left as it was)."""
        m = msg.meta
        actor = m["actor_id"]
        if m["first"]:
            if m["seq"] != 0:
                raise ProtocolError("bad_sequence", "first chunk must have seq 0")
            self.open.pop(actor, None)
            return None, 0
        entry = self.open.get(actor)
        if entry is None or entry[0] != m["episode_id"] or entry[1] != m["seq"]:
            raise ProtocolError("bad_sequence", f"chunk {m['seq']} does not continue an open episode of {actor}")
        return entry[2], entry[3]

    def advance(self, msg: Message, tail, step: int = 0) -> None:
        """Record that the chunk was applied: close its episode if it ended, else expect the next."""
        m = msg.meta
        actor = m["actor_id"]
        if m["terminal"] or m["truncated"]:
            self.open.pop(actor, None)
            summary = episode_summary(m)
            if summary is not None:
                self.episodes.append(summary)
            return
        self.open[actor] = (m["episode_id"], m["seq"] + 1, tail, step + m["n_steps"])
        self.open.move_to_end(actor)
        while len(self.open) > self.max_open:
            self.open.popitem(last=False)


class Assembler(EpisodeStreams):
    """DQN: chunks become replay transitions; the tail is the ids of the newest frames."""

    def __init__(self, replay: ReplayMemory, spec: ObsSpec, max_open: int = 4096):
        super().__init__(max_open)
        self.replay, self.spec = replay, spec

    def add(self, msg: Message) -> int:
        """Insert one chunk; returns the transitions added. Raises ProtocolError on rejection."""
        check_experience(msg, self.spec)
        tail, step = self.continuing(msg)
        m, a = msg.meta, msg.arrays
        h, k = self.spec.history, self.spec.frames_per_step
        ids = self.replay.add_frames(a["frames"])
        pos = 0
        if tail is None:
            tail, pos = ids[:h].copy(), h
        n = m["n_steps"]
        for i in range(n):
            last = i == n - 1
            terminal = bool(m["terminal"]) and last
            if terminal:
                nxt = tail
            else:
                nxt = np.concatenate([tail, ids[pos:pos + k]])[-h:]
                pos += k
            self.replay.add(tail, int(a["actions"][i]), float(a["rewards"][i]), terminal,
                            bool(m["truncated"]) and last, nxt, (m["episode_id"], step + i))
            tail = nxt
        self.advance(msg, tail, step)
        return n
