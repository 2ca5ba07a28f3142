"""One episode stream per actor game (an actor process may play several games side by side,
`settings.games`; a chunk names its game, 0 when it does not): which chunk comes next, and what
the learner keeps between chunks. Every algorithm's assembler (learner/ingest.py for DQN's replay, learner/rollouts.py
for A3C's rollouts) builds on it.

A chunk is applied whole or not at all. A chunk that does not continue its actor's open
episode (lost or reordered message, restarted actor) is rejected: no episode is ever stitched
onto another. The open episode still waits for its own next chunk, so a stray or forged chunk
under an actor's id cannot break that actor's honest stream.
"""
from __future__ import annotations

import collections
import math

from protos import Message, ProtocolError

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


def stream_key(meta: dict) -> tuple:
    """The stream a chunk belongs to: its actor and which of the actor's games played it."""
    return meta["actor_id"], meta.get("game", 0)


class EpisodeStreams:
    """The open episode of each actor, the chunk expected next, and what the learner keeps of
    it between chunks (its `tail`: the newest `history` frames, or their ids)."""

    def __init__(self, max_open: int = 4096):
        self.max_open = max_open
        # (actor, game) -> (episode, seq, tail, steps applied so far)
        self.open: collections.OrderedDict = collections.OrderedDict()
        self.episodes: list = []  # summaries of finished episodes, taken by drain_episodes()

    def drain_episodes(self) -> list:
        out, self.episodes = self.episodes, []
        return out

    def continuing(self, msg: Message):
        """(tail, step): what the chunk continues from and the episode step its first
        transition is, or (None, 0) for an episode's first chunk. Raises ProtocolError if the
        chunk does not continue it (the open episode is left as it was)."""
        m = msg.meta
        actor = stream_key(m)
        if m["first"]:
            if m["seq"] != 0:
                raise ProtocolError("bad_sequence", "first chunk must have seq 0")
            self.open.pop(actor, None)
            return None, 0
        entry = self.open.get(actor)
        if entry is None or entry[0] != m["episode_id"] or entry[1] != m["seq"]:
            raise ProtocolError("bad_sequence", f"chunk {m['seq']} does not continue an open episode of {actor[0]} "
                                            f"(game {actor[1]})")
        return entry[2], entry[3]

    def advance(self, msg: Message, tail, step: int = 0) -> None:
        """Record that the chunk was applied: close its episode if it ended, else expect the next."""
        m = msg.meta
        actor = stream_key(m)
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
