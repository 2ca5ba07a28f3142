"""DQN: validated experience chunks become replay transitions, one episode stream per actor
(learner/streams.py); the learner keeps the ids of each actor's newest frames between chunks."""
from __future__ import annotations

import numpy as np

from learner.replay import ReplayMemory
from learner.streams import EpisodeStreams
from protos import Message
from protos.experience import ObsSpec, check_experience


class Assembler(EpisodeStreams):
    """DQN: chunks become replay transitions, each linked to the one before it in its episode
    (n-step returns); the tail is the ids of the newest frames and the last transition's
    (slot, serial)."""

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
        pos, before = 0, None
        if tail is None:
            tail, pos = ids[:h].copy(), h
        else:
            tail, before = tail
        n = m["n_steps"]
        for i in range(n):
            last = i == n - 1
            terminal = bool(m["terminal"]) and last
            if terminal:
                nxt = tail
            else:
                nxt = np.concatenate([tail, ids[pos:pos + k]])[-h:]
                pos += k
            added = self.replay.add(tail, int(a["actions"][i]), float(a["rewards"][i]), terminal,
                                    bool(m["truncated"]) and last, nxt, (m["episode_id"], step + i))
            if before is not None:
                self.replay.link(before, added)
            tail, before = nxt, added
        self.advance(msg, (tail, before), step)
        return n
