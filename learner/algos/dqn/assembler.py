"""DQN: admitted experience chunks become replay transitions. The stream's tail (kept by the
gate between chunks) is the ids of the newest `history` frames and the last transition's
(slot, serial), so each transition links to the one before it in its episode (n-step returns)."""
from __future__ import annotations

import numpy as np

from learner.gate import Chunk
from learner.algos.dqn.replay import ReplayMemory
from protos.experience import ObsSpec


class Assembler:
    def __init__(self, replay: ReplayMemory, spec: ObsSpec):
        self.replay, self.spec = replay, spec

    def add(self, chunk: Chunk) -> tuple:
        """Insert one admitted chunk; returns (transitions added, the stream's new tail)."""
        m, a = chunk.meta, chunk.arrays
        h, k = self.spec.history, self.spec.frames_per_step
        ids = self.replay.add_frames(a["frames"])
        pos, before = 0, None
        if chunk.tail is None:
            tail, pos = ids[:h].copy(), h
        else:
            tail, before = chunk.tail
        n, step = m["n_steps"], chunk.step
        given = a.get("priorities")  # Ape-X: the actor's first priority of each step
        for i in range(n):
            last = i == n - 1
            terminal = bool(m["terminal"]) and last
            if terminal:
                nxt = tail
            else:
                nxt = np.concatenate([tail, ids[pos:pos + k]])[-h:]
                pos += k
            added = self.replay.add(tail, int(a["actions"][i]), float(a["rewards"][i]), terminal,
                                    bool(m["truncated"]) and last, nxt, (m["episode_id"], step + i),
                                    None if given is None else float(given[i]))
            if before is not None:
                self.replay.link(before, added)
            tail, before = nxt, added
        return n, (tail, before)
