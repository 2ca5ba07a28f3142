"""A3C rollouts built by hand, as an actor of the test network `NET` would send them: for the
A3C tests (tests/learner/algos/a3c/), the device tests and the learner group's ranks."""
from __future__ import annotations

import numpy as np

from protos import decode, encode
from protos.experience import ObsSpec

NET = {"arch": "mnih2013", "history": 6, "height": 60, "width": 80, "n_actions": 3}


def chunk(actor, episode, seq, first, frames, actions, logp, h, c, terminal=False, truncated=False, version=0,
          game=None):
    n = len(actions)
    meta = {"actor_id": actor, "episode_id": episode, "seq": seq, "first": first, "terminal": terminal,
            "truncated": truncated, "n_steps": n, "policy_version": version, "chunk": seq}
    if game is not None:
        meta["game"] = game
    arrays = {"frames": frames, "actions": np.asarray(actions, np.int32), "rewards": -np.ones(n, np.float32),
              "raw_rewards": -np.ones(n, np.float32), "behaviour_logp": np.asarray(logp, np.float32),
              "lstm_h": h, "lstm_c": c}
    return decode(encode("experience", meta, arrays))


def learner_spec():
    return ObsSpec(60, 80, 6, 6, 3, 1, 32)


def random_rollouts(asm, rng, lengths_terminal):
    """Rollouts of the given (steps, terminal) from distinct actors, with random frames and states."""
    out = []
    for i, (n, terminal) in enumerate(lengths_terminal):
        frames = rng.integers(0, 255, (6 + 6 * (n - int(terminal)), 60, 80), dtype=np.uint8)
        h, c = (rng.standard_normal((1, 32)).astype(np.float32) * 0.3 for _ in range(2))
        msg = chunk(f"a{i}", 1, 0, True, frames, rng.integers(0, 3, n).tolist(), [-1.0] * n, h, c,
                    terminal=terminal, truncated=not terminal)
        msg.arrays["rewards"] = rng.standard_normal(n).astype(np.float32)
        out.append(asm.add(msg))
    return out
