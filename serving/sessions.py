"""The policy server's sessions (named by the client): what each keeps between calls, the LSTM
state of a recurrent policy, and for raw screens the preprocessing state and history stack,
exactly as an actor keeps them; and how long they live: an idle session is freed after
`session_timeout_s`, and at most `max_sessions` are kept (the longest idle goes first).
"""
from __future__ import annotations

import collections
import dataclasses

import numpy as np

from common.config import EnvConfig
from common.preprocess import FramePreprocessor


@dataclasses.dataclass
class Session:
    seen: float
    state: tuple | None = None  # LSTM (h, c), each (1, size)
    stack: collections.deque | None = None  # raw input: the newest `history` frames
    pre: FramePreprocessor | None = None

    def restart(self) -> None:
        """A new episode: no LSTM state, no screens before it."""
        self.state = self.stack = self.pre = None

    def push_screens(self, screens: np.ndarray, env: EnvConfig, history: int) -> np.ndarray:
        """Preprocess raw screens (k, 3 or 1, H, W) as an actor does and push them onto the
        stack; a new stack is filled with its first frame. The newest `history` frames."""
        if self.pre is None:
            self.pre = FramePreprocessor(env.downsample, env.delta_frames, planar=True, gray=False)
            self.stack = collections.deque(maxlen=history)
        frames = self.pre(screens if screens.shape[1] == 3 else np.repeat(screens, 3, axis=1))
        if not self.stack:
            self.stack.extend([frames[0]] * (history - len(frames)))
        self.stack.extend(frames)
        return np.stack(self.stack)


class Sessions:
    def __init__(self, timeout_s: float, most: int):
        self.timeout_s, self.most = timeout_s, most
        self.by_name: collections.OrderedDict = collections.OrderedDict()  # the longest idle first

    def __len__(self) -> int:
        return len(self.by_name)

    def open(self, name: str, now: float) -> Session:
        """The session `name`, seen now: a new one if there was none or it expired."""
        s = self.by_name.get(name)
        if s is not None and now - s.seen > self.timeout_s:
            s = None  # idle too long: expired, whether or not the sweep has run
        if s is None:
            s = self.by_name[name] = Session(seen=now)
            while len(self.by_name) > self.most:
                self.by_name.popitem(last=False)
        self.by_name.move_to_end(name)
        s.seen = now
        return s

    def drop(self, name: str) -> None:
        self.by_name.pop(name, None)

    def expire(self, now: float) -> int:
        old = [k for k, s in self.by_name.items() if now - s.seen > self.timeout_s]
        for k in old:
            del self.by_name[k]
        return len(old)

    def load_states(self, names: list, state: tuple) -> None:
        """Row i of the LSTM state (h, c) from the session names[i], where it has one (the rows
        of the others stay as they are: fresh)."""
        for i, name in enumerate(names):
            s = self.by_name.get(name) if name else None
            if s is not None and s.state is not None:
                state[0][i], state[1][i] = s.state[0][0], s.state[1][0]

    def keep_states(self, names: list, state: tuple) -> None:
        """The session names[i], where it is still kept, holds row i of the step's new state."""
        h, c = state
        for i, name in enumerate(names):
            s = self.by_name.get(name) if name else None
            if s is not None:
                s.state = (h[i:i + 1].clone(), c[i:i + 1].clone())
