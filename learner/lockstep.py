"""A learner group's loops in step (--group.learners K): which rank this process is, where the
ranks meet, and the turn every rank takes together.

Each turn of the learner's loop, every rank calls `Lockstep.turn` once: one all-reduce of a
short float64 vector (exact for counts below 2^53) holding
- what this rank read since its last turn: observations, frames, episodes, experience bytes;
- its votes: whether it wants an update now (A3C: a batch of rollouts is waiting), whether it
  is stopping (a signal, its time limit);
- rank 0's decisions for the group: publish the weights now, write a checkpoint now.

After it every rank holds the same group counters and the same decisions, so each takes the
same epochs, the same budget's end, the same updates (learner/algos/group.py: one round of
collectives each, a rank without a batch taking an idle step) and publishes the same weights
under the same version: nothing else needs to be agreed. A turn that waits for a slower rank
answers this rank's actors meanwhile (Group.waiting).

The cost is a collective of a few bytes a turn (tests/bench/bench_allreduce.py: its latency on
loopback), and each turn lasts as long as the slowest rank's.
"""
from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass

import torch

from common.config import Config, ConfigError
from common.sockets import parse_address
from learner.algos.group import Group

READ = ("observations", "frames", "episodes", "wire_bytes")  # summed over the ranks
VOTES = ("wants_update", "stopping")  # summed: how many ranks say so
LEAD = ("publish", "checkpoint")  # rank 0's say only


@dataclass(frozen=True)
class Place:
    """This process's place in its group."""

    rank: int
    size: int
    rendezvous: str

    @property
    def lead(self) -> bool:
        return self.rank == 0


def place(cfg: Config, env=os.environ) -> Place | None:
    """Where this learner stands: None for a single learner; else its rank, the group's size and
    where the ranks meet, from --group.* or torchrun's variables (RANK, WORLD_SIZE, MASTER_ADDR,
    MASTER_PORT). ConfigError for a rank outside the group."""
    g = cfg.group
    # torchrun's WORLD_SIZE only under torchrun (its agent sets TORCHELASTIC_RUN_ID): a launcher
    # that sets WORLD_SIZE for other reasons (SLURM, accelerate) does not make a learner a group
    under_torchrun = "TORCHELASTIC_RUN_ID" in env
    size = g.learners if g.learners > 1 or not under_torchrun else _int(env.get("WORLD_SIZE"), "WORLD_SIZE", 1)
    if size <= 1:
        return None
    rank = g.rank if g.rank >= 0 else _int(env.get("RANK"), "RANK", 0)
    if not 0 <= rank < size:
        raise ConfigError(f"--group.rank {rank} is outside a group of {size} learners (0 to {size - 1})")
    where = g.rendezvous
    if not where:
        if env.get("MASTER_ADDR") and env.get("MASTER_PORT"):
            where = "env://"  # torchrun's: its agent may hold the store already
        else:
            where = f"tcp://127.0.0.1:{cfg.service.port + 9}"
    if not where.startswith(("tcp://", "file://", "env://")):
        raise ConfigError(f"--group.rendezvous {where!r}: give tcp://HOST:PORT or file://PATH")
    listed = [a for a in g.addresses.split(",") if a.strip()]
    if "," in g.addresses and len(listed) != size:
        raise ConfigError(f"--group.addresses lists {len(listed)} addresses for a group of {size} learners: "
                          "give one per rank, or a template with {rank} and {port}")
    for r in range(size):
        try:
            parse_address(rank_address(g.addresses, r, rank_port(cfg, r)))
        except (KeyError, IndexError, ValueError) as e:
            raise ConfigError(f"--group.addresses {g.addresses!r} gives no tcp://HOST:PORT for rank {r} ({e}): "
                              "a template may name {rank} and {port} only") from None
    return Place(rank, size, where)


def rank_port(cfg: Config, rank: int, port: int | None = None) -> int:
    """The port a rank binds for `port` (default --service.port): rank r's is it plus r * --group.port_stride."""
    return (cfg.service.port if port is None else port) + rank * cfg.group.port_stride


def rank_address(addresses: str, rank: int, port: int) -> str:
    """Where actors reach `rank` (--group.addresses): the rank's own of a comma-separated list,
    or the template with its {rank} and {port} (its control port) filled in."""
    if "," in addresses:
        return addresses.split(",")[rank].strip().format(rank=rank, port=port)
    return addresses.format(rank=rank, port=port)


def _int(value, name: str, default: int) -> int:
    if value in (None, ""):
        return default
    try:
        return int(value)
    except ValueError:
        raise ConfigError(f"the environment's {name}={value!r} is not a number") from None


class Lockstep:
    def __init__(self, group: Group):
        self.group = group
        self.turns = 0

    def turn(self, read: dict, votes: dict, lead: dict, actors: int = 0) -> dict:
        """The group's sums of `read` and `votes`, rank 0's `lead` (module docstring), and
        "actors": the live actors of each rank (a list by rank), for placing new ones."""
        own, size = self.group.rank == 0, self.group.size
        slots = [0.0] * size
        slots[self.group.rank] = float(actors)
        v = torch.tensor([float(read.get(k, 0)) for k in READ] + [float(bool(votes.get(k))) for k in VOTES]
                         + [float(bool(lead.get(k))) if own else 0.0 for k in LEAD] + slots, dtype=torch.float64)
        self.group.sum_(v)
        self.turns += 1
        values = v.tolist()
        named = dict(zip(READ + VOTES + LEAD, values))
        out = {k: int(x) if k in READ or k in VOTES else bool(x) for k, x in named.items()}
        out["actors"] = [int(x) for x in values[-size:]]
        return out


SLOTS = 16  # checkpoints of each rank compared when the group resumes


def common_turn(group: Group, mine: list) -> tuple | None:
    """The newest turn, (observations, updates) as a checkpoint's name says, for which every
    rank holds a checkpoint: what the group resumes from, each rank from its own file of that
    turn (a rank killed while it wrote the newest has only the one before). `mine`: this
    rank's turns. None: no rank holds one (the group starts afresh). CheckpointError on every
    rank where some hold checkpoints but of no turn in common."""
    from common.checkpoint import CheckpointError

    newest = sorted(set((int(o), int(u)) for o, u in mine), key=lambda t: (t[1], t[0]))[-SLOTS:]
    slots = torch.full((SLOTS, 2), -1.0, dtype=torch.float64)
    for i, (o, u) in enumerate(newest):
        slots[i, 0], slots[i, 1] = float(o), float(u)
    every = [{(int(o), int(u)) for o, u in t.tolist() if u >= 0} for t in group.gather(slots)]
    if not any(every):
        return None
    common = set.intersection(*every)
    if not common:
        held = "; ".join(f"rank {r}: {sorted(s, key=lambda t: t[1])[-3:] or 'none'}" for r, s in enumerate(every))
        raise CheckpointError(f"the ranks hold checkpoints of no turn in common (the (observations, updates) of their "
                              f"newest: {held}); give every rank its own RUN/rank{{r}} of the same run")
    return max(common, key=lambda t: (t[1], t[0]))


def learn_alike(group: Group, learning: dict) -> None:
    """Check that every rank learns the same way (`learning`: the algorithm, its network and
    settings, the game's, the budget): ranks that do not would issue collectives of other sizes.
    ConfigError on every rank otherwise, naming the ranks that differ from rank 0."""
    text = json.dumps(learning, sort_keys=True, default=str).encode()
    digest = float(int.from_bytes(hashlib.sha256(text).digest()[:6], "big"))  # exact in a float64
    every = [float(t.item()) for t in group.gather(torch.tensor([digest], dtype=torch.float64))]
    others = [r for r, d in enumerate(every) if d != every[0]]
    if others:
        raise ConfigError(f"ranks {others} of the group do not learn as rank 0 does (another algorithm, network, "
                          "game or budget setting): give every rank the same --config and flags, but --group.rank")


def agree(group: Group, counts: dict) -> None:
    """Check that every rank starts from the same counts (its updates, the group's
    observations): ranks resume each from its own checkpoint, written at the same turn.
    CheckpointError on every rank otherwise, naming what each rank holds."""
    from common.checkpoint import CheckpointError

    keys = sorted(counts)
    mine = torch.tensor([float(counts[k]) for k in keys], dtype=torch.float64)
    every = [t.tolist() for t in group.gather(mine)]
    if any(v != every[0] for v in every):
        held = "; ".join(f"rank {r}: " + ", ".join(f"{k} {int(x)}" for k, x in zip(keys, v)) for r, v in enumerate(every))
        raise CheckpointError(f"the ranks' checkpoints are not of one turn ({held}): resume every rank from the "
                              "same turn's checkpoint (each rank's RUN/rank{r}/checkpoints/latest.json names its own)")


class Placer:
    """Rank 0's choice of a rank for each new actor: the one with the fewest live actors, as of
    the last turn, counting also the actors it placed that no turn shows yet (at rank 0 they
    are counted from the next turn; elsewhere once they said hello there, a turn or two later).
    A placement stops being counted so when the turns show its rank's actors grow, or after
    `settle_s`. Ties go to the lowest rank: rank 0 keeps an actor unless another has fewer.
    Rank 0 counts in its own slot neither the actors it sent away (they go silent here) nor
    lost ones; an actor that ignored a redirect is counted again once it is heard from."""

    def __init__(self, size: int, address, settle_s: float = 10.0):
        self.address, self.settle_s = address, settle_s  # address(rank) -> str
        self.loads = [0] * size
        self.pending: list = []  # (monotonic time, rank) of placements no turn shows yet

    def counted(self, loads: list) -> None:
        """The live actors of each rank, as this turn shows them."""
        grew = [max(0, new - old) for old, new in zip(self.loads, loads)]
        waiting = []
        for t, r in self.pending:
            if grew[r]:
                grew[r] -= 1
            else:
                waiting.append((t, r))
        self.pending, self.loads = waiting, list(loads)

    def __call__(self, now: float) -> str | None:
        """The address of the rank a new actor should join; None: this one (rank 0)."""
        self.pending = [(t, r) for t, r in self.pending if now - t < self.settle_s]
        loads = list(self.loads)
        for _, r in self.pending:
            loads[r] += 1
        best = min(range(len(loads)), key=lambda r: (loads[r], r))
        self.pending.append((now, best))
        return None if best == 0 else self.address(best)
