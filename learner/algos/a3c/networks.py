"""LSTM-A3C's head over the thesis's convolutional trunk (common/networks.py): one LSTM layer,
then a softmax policy and a value (thesis 4.2). Registered by plugin.py as the head
`lstm_actor_critic`."""
from __future__ import annotations

import torch
from torch import nn

from common.networks import ConvTrunk


class RecurrentActorCritic(nn.Module):
    """LSTM-A3C (thesis 4.2): the DQN's convolutional trunk, one LSTM layer, then a softmax
    policy head and a value head of size one that share everything below them."""

    recurrent = True

    def __init__(self, arch: str, history: int, height: int, width: int, n_actions: int, lstm_size: int = 256,
                 normalize_input: bool = False):
        super().__init__()
        self.trunk = ConvTrunk(arch, history, height, width, normalize_input)
        self.lstm = nn.LSTMCell(self.trunk.out_dim, lstm_size)
        self.policy = nn.Linear(lstm_size, n_actions)
        self.value = nn.Linear(lstm_size, 1)
        self.lstm_size = lstm_size

    def initial_state(self, batch: int = 1) -> tuple:
        z = torch.zeros(batch, self.lstm_size, device=self.policy.weight.device)
        return z, z.clone()

    def forward(self, frames: torch.Tensor, state: tuple, starts: torch.Tensor | None = None):
        """frames (T, B, history, H, W) uint8; state (h, c) each (B, lstm_size) before the first
        step; starts (T, B) bool: an episode begins at that step, so the state is zeroed first.
        Returns logits (T, B, A), values (T, B) and the state after the last step.

        Trunk and heads run one time step at a time, as on the actor, so a rollout recomputed
        here (B = 1) gives bit for bit the numbers the actor computed (the learner's
        --a3c.exact_recompute; its updates otherwise use `sequences`)."""
        h, c = state
        logits, values = [], []
        for t in range(frames.shape[0]):
            if starts is not None:
                keep = (~starts[t]).float().unsqueeze(1)
                h, c = h * keep, c * keep
            h, c = self.lstm(self.trunk(frames[t]), (h, c))
            logits.append(self.policy(h))
            values.append(self.value(h).squeeze(-1))
        return torch.stack(logits), torch.stack(values), (h, c)

    def sequences(self, frames: torch.Tensor, lengths: list, state: tuple):
        """B sequences of different lengths, one after the other in frames (sum(lengths),
        history, H, W) uint8, each from its own state (h, c) (B, lstm_size). The trunk sees only
        the real frames, in one call; the LSTM then runs over them padded to the longest, in one
        call (padding comes after a sequence's end, so no real step reads it). Returns logits
        (longest, B, A) and values (longest, B); past a sequence's end they are padding. The
        numbers are `forward`'s but for the last bits (a convolution over a larger batch)."""
        feats = self.trunk(frames).split(list(lengths))
        padded = nn.utils.rnn.pad_sequence(feats)  # (longest, B, features)
        cell, (h, c) = self.lstm, state
        # in float32 whatever autocast says: its rule for cuDNN's LSTM is float16 (not the
        # bfloat16 asked for), whose backward pass underflows without a loss scaler
        with torch.autocast(padded.device.type, enabled=False):
            hs = torch.lstm(padded.float(), (h.unsqueeze(0).float(), c.unsqueeze(0).float()),
                            [cell.weight_ih, cell.weight_hh, cell.bias_ih, cell.bias_hh],
                            True, 1, 0.0, self.training, False, False)[0]
        return self.policy(hs), self.value(hs).squeeze(-1)
