"""What the learner service asks of an algorithm: its record (`Algorithm`, one per folder of
the wing: its algorithm.py, listed in registry.py) and its trainer's small role interfaces, in
the manner of Acme's. Every trainer is a `Trainer`; the others are capabilities a trainer may have, and the
service uses each only where the trainer has it (no no-op methods to fill in).

A trainer reads the service's counters through `Progress` and never writes them; it takes
chunks the gate admitted, and reports what one gave through `Ingested`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, NamedTuple, Protocol, runtime_checkable

from torch import nn

from common.config import Config, RunConfig
from common.devices import Resolved
from learner.gate import BASE_ARRAYS, ArrayCheck, Chunk, Rules
from protos.experience import ObsSpec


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
class Grouped(Protocol):
    """A trainer that can learn in a group of learners (learner/lockstep.py): every rank asks
    it the same questions at the same turns."""

    def grouped(self, group) -> None:
        """Take the group (learner/algos/group.py) its updates reduce over."""

    def wants_update(self, at: Progress) -> bool:
        """This rank's vote for an update this turn (the group updates if any rank votes)."""

    def group_round(self, at: Progress) -> bool:
        """This rank's part of the group's update: its batch, or an idle step without one."""

    def align(self) -> float:
        """Make its weights and optimizer state rank 0's (Group.align); how far they were."""


@runtime_checkable
class Replays(Protocol):
    """A trainer with a replay memory that can be saved beside a checkpoint."""

    snapshots: bool  # whether the run asked for it (--dqn.replay_snapshot)

    def replay_arrays(self, streamed: bool = False) -> dict:
        """The replay memory as numpy arrays (a view: copy it to keep it); streamed: its frames
        may be an object checkpoint.save_arrays streams (learner/algos/dqn/frame_snapshot.py)."""

    def restore_replay(self, arrays: dict) -> int:
        """Load arrays saved by replay_arrays (ValueError if they do not fit); returns the size."""


@dataclass(frozen=True)
class Algorithm:
    """What the rest of the system needs of an algorithm: the network actors act with (its
    description, whose head fixes the acting rule, common/acting.py), the trainer the learner
    service drives, which of the trainer's state dicts holds the acting network in a
    checkpoint, the thesis's epoch and evaluation sizes, the agent steps per experience
    message, the arrays a chunk carries and how the gate checks them, the actor settings it
    adds, how it is evaluated, and its part of the progress line."""

    name: str
    network: Callable[[Config, ObsSpec], tuple]  # -> (network description, experience spec)
    trainer: Callable[[Config, dict, ObsSpec, Resolved], Trainer] | None  # (cfg, net, spec, device); None: nothing trains
    policy_key: str | None  # the trainer state dict that holds the acting network
    epoch_observations: int  # thesis 5.4
    eval_observations: int  # thesis 5.4
    steps_per_message: Callable[[Config], int]
    games: int | None = None  # games `doomfleet train` plays at once, --run.games_per_actor to a process; None: a process per core
    # what a chunk carries beyond frames, actions, rewards and raw_rewards (settings.arrays):
    # names, or name -> learner.gate.ArrayCheck (a name alone: finite values); a function of the
    # config where options add some
    arrays: tuple | dict | Callable[[Config], tuple | dict] = ()
    eval_epsilon: Callable[[Config], float] = lambda cfg: 0.0  # exploration of an epsilon-greedy head while evaluated
    config: tuple | None = None  # (section name, dataclass): its config section, registered with it
    settings: Callable[[Config], dict] = lambda cfg: {}  # ActorSettings fields it sets (protos/settings.py), e.g. priority_gamma
    progress: Callable[[dict], list] = lambda row: []  # its parts of the progress line, from a metrics row (learner/run/progress.py)
    metrics: tuple = ()  # the common.metric_names.Metric of each figure its trainer's metrics() gives (docs/metrics.md)

    @property
    def trains(self) -> bool:
        return self.trainer is not None

    def array_checks(self, cfg: Config) -> dict:
        """Each array it asks of actors beyond the base four, with the gate's check of it."""
        arrays = self.arrays(cfg) if callable(self.arrays) else self.arrays
        return dict(arrays) if isinstance(arrays, dict) else {name: ArrayCheck() for name in arrays}

    def chunk_arrays(self, cfg: Config) -> tuple:
        """Every array a chunk carries for it (the gate's rules, the welcome's settings.arrays)."""
        return BASE_ARRAYS + tuple(self.array_checks(cfg))

    def rules(self, cfg: Config, spec: ObsSpec) -> Rules:
        """What the gate admits for this algorithm (learner/gate.py)."""
        return Rules(spec, self.chunk_arrays(cfg), cfg.run.games_per_actor, self.steps_per_message(cfg),
                     cfg.env.action_repeat, self.array_checks(cfg))


def trunk(cfg: Config, spec: ObsSpec) -> dict:
    """The description of the convolutional trunk over the run's observations (thesis 4.1)."""
    return {"arch": cfg.net.arch, "history": spec.history, "height": spec.height, "width": spec.width,
            "n_actions": spec.n_actions}
