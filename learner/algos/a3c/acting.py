"""LSTM-A3C's acting rule, for its head `lstm_actor_critic`: sample the softmax policy (or take
its most probable action), and carry the LSTM state from step to step (thesis 4.2); the
behaviour log-probability of each chosen action is returned for the learner's off-policy
checks. The protocol of acting rules is common/acting.py's."""
from __future__ import annotations

import numpy as np
import torch

from common.acting import Acting, Step, as_input


class LSTMActing(Acting):
    """Sampling an LSTM actor-critic's softmax policy, one time step for the batch."""

    recurrent = True
    # the log-probability of each sampled action, and the LSTM state before a chunk's first
    # step (the learner recomputes the rollout from it); all three for a learner that names none
    gives = {"behaviour_logp": "logp", "lstm_h": "state", "lstm_c": "state"}
    sends = ("behaviour_logp", "lstm_h", "lstm_c")
    # how `doomfleet export` writes the network (doomfleet/onnx_model.py) and LocalPolicy acts with
    # it: the logits, the value and the LSTM state after the step, from the state before it
    export = {"acting": "softmax", "outputs": ("logits", "value"), "state": ("h", "c")}

    def __init__(self, model: torch.nn.Module, seed: int):
        self.model = model
        self._gen = torch.Generator().manual_seed(seed)

    def initial_state(self, n: int = 1) -> tuple:
        return self.model.initial_state(n)

    def step(self, stacks: np.ndarray, state=None, epsilon=0.0, greedy=None, outputs: bool = True,
             logp: bool = True) -> Step:
        """state (h, c) before the step, each (n, size), or None for fresh episodes; greedy
        (n,) bool takes the most probable action instead of a sample; epsilon is ignored (the
        policy explores by sampling; the log-probabilities always come). The trunk and the LSTM see the batch as one time step,
        exactly as the learner recomputes a rollout of one actor (bit for bit at n = 1)."""
        n = len(stacks)
        state = self.model.initial_state(n) if state is None else state
        with torch.inference_mode():
            logits, values, new_state = self.model(as_input(self.model, stacks)[None], state)
            # sampled on the CPU, whatever the model's device: one random stream for every device
            log_probs = torch.log_softmax(logits[0].float(), -1).cpu()
            probs = log_probs.exp()
            actions = torch.multinomial(probs, 1, generator=self._gen)[:, 0]
            if greedy is not None and np.any(greedy):
                actions = torch.where(torch.from_numpy(np.asarray(greedy, bool)), probs.argmax(-1), actions)
            logp = log_probs.gather(1, actions[:, None])[:, 0]
        out = {"probs": probs.numpy().astype(np.float32), "value": values[0].float().cpu().numpy()} if outputs else {}
        return Step(actions.numpy().astype(np.int64), logp.numpy().astype(np.float32), out, new_state)
