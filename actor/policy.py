"""The actor's policy: the shared acting step (common/acting.py) over the stacks of the actor's
games (one or several, `settings.games`) in one batched forward pass, with the latest weights
the actor received, and each game's recurrent state for its running episode."""
from __future__ import annotations

import numpy as np
import torch

from common.acting import acting_for
from common.networks import load_arrays
from protos.settings import REQUIRED_ARRAYS


class Policy:
    """Acts with the newest weights it holds; before any arrive (version -1) an epsilon-greedy
    rule plays uniformly at random and a sampling rule samples its initial network."""

    def __init__(self, net: dict, seed: int, games: int = 1):
        self.net_desc = net
        self.acting = acting_for(net, seed)
        self.model = self.acting.model
        self.recurrent = self.acting.recurrent
        self.version = -1
        self.epsilon = 1.0  # the learner's schedule (status and weights messages); a sampling rule ignores it
        self.state = self.acting.initial_state(games)
        self.wants_logp = False  # each step's log-probabilities, for chunks that carry them
        self.wants_q = False  # each step's network outputs, for chunks whose arrays are made from them
        self.last_q = None  # the outputs' Q-values (games, actions) of the last step, when wanted
        self.chunk_arrays(None)

    def chunk_arrays(self, asked: tuple | None) -> tuple:
        """The arrays each chunk carries: what the learner's settings list (settings.arrays),
        or, from a learner that lists none, the base four and what the acting rule sends such
        a learner (`sends`). ValueError if the acting rule cannot fill one of them (its
        `gives`: common/acting.py); what it needs to fill them (log-probabilities, outputs) is
        then computed at every step."""
        gives = dict(getattr(self.acting, "gives", {}))
        arrays = REQUIRED_ARRAYS + tuple(getattr(self.acting, "sends", ())) if asked is None else tuple(asked)
        extra = [name for name in arrays if name not in REQUIRED_ARRAYS]
        lacking = [name for name in extra if name not in gives]
        if lacking:
            raise ValueError(f"the learner asks for {', '.join(lacking)}, which the acting rule of its network "
                             f"({self.net_desc['head']}) cannot give (it gives {', '.join(gives) or 'none beyond the base'})")
        needs = {gives[name] for name in extra}
        self.wants_logp, self.wants_q = "logp" in needs, "outputs" in needs
        return arrays

    def load(self, version: int, arrays: dict) -> None:
        """Wire arrays that must fit the network exactly (ValueError otherwise)."""
        load_arrays(self.model, arrays)
        self.version = version

    def begin_episode(self, game: int = 0) -> None:
        """A new episode of `game`: its recurrent state starts from zeros (it lives for one
        episode only)."""
        if self.state is not None:
            with torch.inference_mode():  # the state a step returns is an inference tensor
                for s in self.state:
                    s[game].zero_()

    def state_arrays(self, game: int = 0):
        """The recurrent state of `game` as (layers=1, size) float32 arrays for the wire, or None."""
        if self.state is None:
            return None
        return tuple(np.array(s[game:game + 1].numpy(), np.float32, copy=True) for s in self.state)

    def act_all(self, stacks: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """(actions, their behaviour log-probabilities or None), one per game, for (games,
        history, h, w) stacks: one forward pass for all the games."""
        eps = 1.0 if self.version < 0 else self.epsilon
        step = self.acting.step(stacks, self.state, epsilon=eps, outputs=self.wants_q, logp=self.wants_logp)
        self.state = step.state
        self.last_q = step.outputs.get("q") if self.wants_q else None
        return step.actions, step.logp

    def state_value(self, stack: np.ndarray) -> float:
        """max_a Q(stack, a) under the weights held (the bootstrap of a chunk's last priority)."""
        return float(self.acting.step(stack[None], epsilon=0.0, outputs=True).outputs["q"][0].max())

    def act(self, stack: np.ndarray) -> tuple[int, float | None]:
        """(action, its behaviour log-probability or None) for one (history, h, w) stack, of a
        policy of one game (evaluation)."""
        actions, logp = self.act_all(stack[None])
        return int(actions[0]), None if logp is None else float(logp[0])
