"""A learner group: K learner processes (ranks) that take every update together through
torch.distributed (gloo between CPUs, NCCL between GPUs), as DD-PPO's and IMPALA's learners do.

Each rank computes the gradient of its own batch. `Group.gradients` then sums over the ranks
each gradient times its rank's weight, and the weights, in one all-reduce of one flat buffer:

- a loss that is its batch's mean (DQN) gives weight n, its batch's size, and is divided by
  the total: the gradient of the mean over the union of the ranks' batches, whatever their sizes;
- a loss that is its batch's sum (A3C) is summed as it is: the gradient of the union's sum.

A rank with no batch joins with weight 0. Every rank then takes the same optimizer step from
the same gradient, so the weights, the optimizer's state and the update count stay equal on
every rank: one update of the group is one update of a single learner on the union (a test
checks it to float tolerance). What else a batch's numbers depend on is reduced the same way
before the backward pass: the input statistics (`reduce`, --*.normalize_input) and the moments
of A3C's normalized advantages (`moments`). One exception: prioritized replay scales each
batch's importance weights by that batch's largest (priorities.py), so each shard's batch is
scaled by its own largest, not the union's.

Every rank must issue the same collectives in the same order: an update is one round, and a
rank without a batch still takes part in each of its collectives (the algorithms' `idle_step`).
While a collective waits for the other ranks, `waiting` is called (the service answers its
actors meanwhile). K = 1 builds no group: a single learner runs as it always did.
"""
from __future__ import annotations

import datetime
import os
import time
from typing import Callable, Iterable

import torch
import torch.distributed as dist


class Group:
    def __init__(self, rank: int, size: int, device: torch.device | None = None,
                 waiting: Callable[[], None] | None = None):
        """A view of the process group this process joined (`join`); device: where the
        update's tensors live (the buffers reduced are there; NCCL needs CUDA). waiting: called
        again and again while a collective is in flight; it should block a little each time (a
        socket poll with a time-out of a millisecond), or the wait spins a core."""
        self.rank, self.size = rank, size
        self.device = device or torch.device("cpu")
        self.waiting = waiting  # called while a collective waits for the other ranks
        self.collectives = 0  # collectives issued: equal on every rank after each round
        self.wait_s = 0.0  # time spent waiting in them

    @classmethod
    def join(cls, init_method: str, rank: int, size: int, backend: str = "auto",
             device: torch.device | None = None, timeout_s: float = 300.0,
             waiting: Callable[[], None] | None = None) -> "Group":
        """Join the group at `init_method` (tcp://HOST:PORT of rank 0, file://PATH, or env:// as
        torchrun sets it) as `rank` of `size`; every rank waits here for all the others, up to
        timeout_s, which also bounds each collective later. waiting: see __init__."""
        device = device or torch.device("cpu")
        if backend == "auto":  # NCCL for the update's CUDA tensors, gloo for the turns' small CPU ones
            backend = "cpu:gloo,cuda:nccl" if device.type == "cuda" else "gloo"
        timeout = datetime.timedelta(seconds=timeout_s)
        store = _attempt_store(init_method, rank, size, timeout, os.environ)
        if store is None:
            dist.init_process_group(backend, init_method=init_method, rank=rank, world_size=size, timeout=timeout)
        else:
            dist.init_process_group(backend, store=store, rank=rank, world_size=size, timeout=timeout)
        return cls(dist.get_rank(), dist.get_world_size(), device, waiting)

    @staticmethod
    def leave() -> None:
        if dist.is_initialized():
            dist.destroy_process_group()

    # -- collectives ------------------------------------------------------------------------
    def sum_(self, tensor: torch.Tensor) -> torch.Tensor:
        """Sum `tensor` over the ranks, in place; every rank gets the same values."""
        self.collectives += 1
        started = time.perf_counter()
        if self.waiting is None:
            dist.all_reduce(tensor)
        else:
            work = dist.all_reduce(tensor, async_op=True)
            while not work.is_completed():
                self.waiting()
            work.wait()  # raises what the collective raised (a rank gone, a time-out)
        self.wait_s += time.perf_counter() - started
        return tensor

    def gradients(self, params: Iterable[torch.Tensor], weight: float, mean: bool) -> float:
        """Replace each parameter's gradient by the group's (module docstring) and return the
        ranks' total weight; 0: no rank had a batch, and no step should be taken. A parameter
        without a gradient here contributes zeros; one without a gradient on every rank keeps
        none, as a single learner's would (its optimizer then leaves it)."""
        params = list(params)
        sizes = [p.numel() for p in params]
        total_size = sum(sizes)
        device = params[0].device if params else self.device
        flat = torch.zeros(total_size + len(params) + 1, dtype=torch.float32, device=device)
        at = 0
        for i, (p, n) in enumerate(zip(params, sizes)):
            if p.grad is not None and weight:
                flat[at:at + n].copy_(p.grad.reshape(-1))
                if mean:
                    flat[at:at + n].mul_(weight)
                flat[total_size + i] = 1.0  # this parameter has a gradient on this rank
            at += n
        flat[-1] = float(weight)
        self.sum_(flat)
        total = float(flat[-1])
        if total == 0:
            return 0.0
        if mean:
            flat[:total_size].div_(total)
        had = flat[total_size:-1].tolist()
        at = 0
        for p, n, h in zip(params, sizes, had):
            p.grad = None if h == 0 else flat[at:at + n].view_as(p)
            at += n
        return total

    def moments(self, x: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor, int]:
        """Mean, standard deviation (unbiased, as torch.std) and count of the values all ranks
        hold in x (None or empty: none here), in float64."""
        buf = torch.zeros(3, dtype=torch.float64, device=self.device)
        if x is not None and x.numel():
            v = x.detach().double().reshape(-1)
            buf[0], buf[1], buf[2] = v.sum(), (v * v).sum(), v.numel()
        self.sum_(buf)
        n = int(buf[2])
        mean = buf[0] / max(n, 1)
        var = (buf[1] - n * mean * mean) / max(n - 1, 1)
        return mean, var.clamp(min=0.0).sqrt(), n

    def align(self, tensors: Iterable[torch.Tensor]) -> float:
        """Make `tensors` (on this group's device; the same list on every rank: a model's
        parameters and buffers, its optimizer's state) rank 0's, in one broadcast, and return
        how far this rank's were from them (the largest absolute difference; 0 on rank 0).
        Every rank takes the same steps from the same gradients, but not always to the last
        bit: which elements a vectorized kernel rounds how is not pinned down across processes.
        So the group is aligned where it matters that it be exact: at its start (each rank
        resumed from its own file) and at each checkpoint (every rank's file the same)."""
        tensors = [t for t in tensors if t.is_floating_point() and t.device == self.device]
        if not tensors:
            return 0.0
        flat = torch.cat([t.detach().reshape(-1).double() for t in tensors])
        mine = flat.clone() if self.rank else None
        self.collectives += 1
        dist.broadcast(flat, src=0)
        at = 0
        for t in tensors:
            n = t.numel()
            with torch.no_grad():
                t.copy_(flat[at:at + n].view_as(t))
            at += n
        return 0.0 if mine is None else float((mine - flat).abs().max())

    def gather(self, tensor: torch.Tensor) -> list:
        """Every rank's `tensor` (same shape and dtype on each), by rank."""
        self.collectives += 1
        out = [torch.empty_like(tensor) for _ in range(self.size)]
        dist.all_gather(out, tensor)
        return out

    def reduce(self, tensor: torch.Tensor) -> torch.Tensor:
        """The sum of a float64 tensor over the ranks (a copy: InputNorm's batch sums)."""
        return self.sum_(tensor.clone())


def _attempt_store(init_method: str, rank: int, size: int, timeout: datetime.timedelta, env) -> "dist.Store | None":
    """Under torchrun's elastic agent (env://), the store where this attempt's ranks meet: the
    agent's, under a prefix of its restart count. The agent keeps one store across the restarts
    of its group, so ranks started again would otherwise read the addresses the ranks of the
    failed attempt left there, and fail to connect to them. None elsewhere (init_method as it is)."""
    attempt = env.get("TORCHELASTIC_RESTART_COUNT")
    if init_method != "env://" or attempt is None:
        return None
    hosts = env.get("TORCHELASTIC_USE_AGENT_STORE") != "True" and rank == 0  # else the agent hosts it
    store = dist.TCPStore(env["MASTER_ADDR"], int(env["MASTER_PORT"]), size, is_master=hosts, timeout=timeout,
                          multi_tenant=hosts)
    return dist.PrefixStore(f"doomfleet/attempt{attempt}/", store)


def shared_tensors(modules: Iterable[torch.nn.Module], optimizer: torch.optim.Optimizer) -> list:
    """What every rank of a group holds equal: the modules' parameters and buffers, and the
    optimizer's state (Group.align)."""
    out = [t for m in modules for t in (*m.parameters(), *m.buffers())]
    return out + [v for state in optimizer.state.values() for v in state.values() if torch.is_tensor(v)]
