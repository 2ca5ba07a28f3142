"""DQN's acting rule, for its heads `q` and `dueling`: epsilon-greedy over the Q-values (thesis
4.1, 5.4); when every stack of a batch explores and no outputs are wanted, no forward pass is
made (random play is nearly free). The protocol of acting rules is common/acting.py's."""
from __future__ import annotations

import numpy as np
import torch

from common.acting import Acting, Step, as_input


class QActing(Acting):
    """Epsilon-greedy over a Q-network."""

    recurrent = False
    # what it fills for a learner that asks: behaviour log-probabilities under the
    # epsilon-greedy rule (a learner of its own that corrects for them), and Ape-X's first
    # priorities, made from the Q-values of each step (actor/game.py)
    gives = {"behaviour_logp": "logp", "priorities": "outputs"}
    # how `doomfleet export` writes the network (doomfleet/onnx_model.py) and LocalPolicy acts with it
    export = {"acting": "epsilon_greedy", "outputs": ("q",)}

    @staticmethod
    def eval_epsilon(cfg) -> float:
        """Thesis 5.4: evaluated with epsilon 0.05, --dqn.eval_epsilon."""
        return cfg.dqn.eval_epsilon

    def __init__(self, model: torch.nn.Module, seed: int):
        self.model = model
        self.n_actions = model.n_actions
        self._rng = np.random.default_rng(seed)

    def initial_state(self, n: int = 1):
        return None

    def step(self, stacks: np.ndarray, state=None, epsilon=0.0, greedy=None, outputs: bool = True,
             logp: bool = False) -> Step:
        """stacks (n, history, h, w) uint8; epsilon a float or (n,) exploration rates; greedy is
        ignored (epsilon 0 is greedy); logp: also the probability of each chosen action under
        the epsilon-greedy rule, eps / A + (1 - eps) for the greedy action (a learner that asks
        for behaviour_logp)."""
        n = len(stacks)
        eps = np.broadcast_to(np.asarray(epsilon, np.float64), (n,))
        uniform = bool((eps >= 1.0).all())
        # epsilon 1 explores without a draw to decide it (the random stream of a uniform policy
        # is then one integer per step, as it always was)
        explore = np.ones(n, bool) if uniform else self._rng.random(n) < eps
        if explore.all() and not outputs and (uniform or not logp):
            actions = self._rng.integers(self.n_actions, size=n)
            return Step(actions, np.full(n, -np.log(self.n_actions), np.float32) if logp else None)
        with torch.inference_mode():
            q = self.model(as_input(self.model, stacks)).float().cpu()
        best = q.argmax(1).numpy().astype(np.int64)
        actions = best.copy()
        if explore.any():
            actions[explore] = self._rng.integers(self.n_actions, size=int(explore.sum()))
        chosen = None
        if logp:
            e = np.minimum(eps, 1.0)
            chosen = np.log(e / self.n_actions + (1.0 - e) * (actions == best)).astype(np.float32)
        return Step(actions, chosen, outputs={"q": q.numpy().astype(np.float32)} if outputs else {})
