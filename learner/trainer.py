"""What the learner service asks of an algorithm's trainer: small role interfaces in the manner
of Acme's. Every trainer is a `Trainer`; the others are capabilities a trainer may have, and the
service uses each only where the trainer has it (no no-op methods to fill in).

A trainer reads the service's counters through `Progress` and never writes them; it takes
chunks the gate admitted, and reports what one gave through `Ingested`.
"""
from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable

from torch import nn

from common.config import RunConfig
from learner.gate import Chunk


def budget(run: RunConfig, epoch_observations: int) -> int:
    """The run's observations: --run.total_observations, or its epochs of the algorithm's size
    unless --run.epoch_observations sets one (thesis 5.4)."""
    return run.total_observations or run.epochs * (run.epoch_observations or epoch_observations)


class Progress(NamedTuple):
    """Where the run stands, for a trainer's schedules (read only)."""

    observations: int  # agent steps received so far in the run
    frames: int  # game frames those steps played (epsilon anneals over these, thesis 5.4)
    version: int  # the weights version last published


class Ingested(NamedTuple):
    transitions: int  # agent steps the chunk held (they count as observations)
    tail: object  # what the trainer keeps of the chunk's stream for its next chunk (learner/gate.py)


@runtime_checkable
class Trainer(Protocol):
    model: nn.Module  # the network actors act with (published as weights)
    updates: int  # optimizer steps so far

    def ingest(self, chunk: Chunk, at: Progress) -> Ingested:
        """Take one chunk the gate admitted (learner/gate.py): it is applied whole, never refused."""

    def train(self, at: Progress) -> bool:
        """Do the updates that are due now; returns whether any was made."""

    def metrics(self) -> dict:
        """Figures for the metrics row: losses/..., charts/..."""

    def state_dict(self) -> dict:
        """Everything a checkpoint needs to resume it exactly (tensors and plain values)."""

    def load_state_dict(self, state: dict) -> None:
        ...


@runtime_checkable
class Explores(Protocol):
    """A trainer whose actors explore on a schedule it sets (DQN's epsilon)."""

    def epsilon(self, at: Progress) -> float:
        ...


@runtime_checkable
class Paced(Protocol):
    """A trainer that sets the pace of collection (DQN's replay ratio): while it says no, the
    service reads no experience and returns no credits, so actors wait."""

    def may_ingest(self, at: Progress, live_actors: int) -> bool:
        ...


@runtime_checkable
class Replays(Protocol):
    """A trainer with a replay memory that can be saved beside a checkpoint."""

    snapshots: bool  # whether the run asked for it (--dqn.replay_snapshot)

    def replay_arrays(self) -> dict:
        """The replay memory as numpy arrays (a view: copy it to keep it)."""

    def restore_replay(self, arrays: dict) -> int:
        """Load arrays saved by replay_arrays (ValueError if they do not fit); returns the size."""
