"""The learner's checkpoints: what one holds (the trainer's state, the run's counters, the
network it was made for, torch's random state, and with --dqn.replay_snapshot the replay
memory beside it), when the loop writes one, and how a learner resumes from one. The files
themselves are the run state's (learner/run/runstate.py); periodic ones go to disk from a
background thread, so the loop goes on serving actors meanwhile.
"""
from __future__ import annotations

import logging
import time

import torch

from common import devices
from common.checkpoint import CheckpointError
from common.metric_names import Metric
from learner.algos.base import Replays, Trainer
from learner.run.runstate import RunState

log = logging.getLogger("learner")

METRICS = (Metric("run/checkpoint_failures", "checkpoints that could not be written", "counter",
                  old=("charts/checkpoint_failures",)),)


class Checkpoints:
    def __init__(self, run_state: RunState, trainer: Trainer, algo_name: str, policy_key: str | None, net: dict,
                 interval_s: float):
        self.run_state, self.trainer, self.net = run_state, trainer, net
        self.algo_name, self.policy_key, self.interval_s = algo_name, policy_key, interval_s
        self.replays = trainer if isinstance(trainer, Replays) and trainer.snapshots else None
        self.last = time.monotonic()  # when the loop last wrote one

    def state_dict(self) -> dict:
        return {"algo": devices.to_host(self.trainer.state_dict()), "counters": self.run_state.c.as_dict(),
                "run_id": self.run_state.run_id, "net": dict(self.net), "algo_name": self.algo_name,
                "policy_key": self.policy_key, "torch_rng": torch.get_rng_state()}

    def restore(self, state: dict) -> None:
        """A checkpoint's state into the trainer and the run's counters (CheckpointError where it
        was made for another network or algorithm, or does not load), then its replay snapshot."""
        if state.get("net") != self.net or state.get("algo_name") != self.algo_name:
            raise CheckpointError(
                f"the checkpoint holds a {state.get('algo_name')} network {state.get('net')}, but this config "
                f"builds a {self.algo_name} network {self.net}; resume without changing env/net settings")
        try:
            self.trainer.load_state_dict(state["algo"])
            self.run_state.restore(state["counters"])
            torch.set_rng_state(state["torch_rng"])
        except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as e:
            raise CheckpointError(f"checkpoint does not fit this learner: {str(e)[:300]}") from None
        self._restore_replay(state)
        c = self.run_state.c
        log.info("resumed %s at %d observations, %d updates, weights v%d", self.run_state.run_id,
                 c.observations, self.trainer.updates, c.version)

    def _restore_replay(self, state: dict) -> None:
        """The replay snapshot the checkpoint names, if asked for. One that is missing, corrupt
        or does not fit is reported and ignored: training then refills the replay."""
        if self.replays is None:
            return
        try:
            n = self.replays.restore_replay(self.run_state.replay_snapshot(state))
        except (CheckpointError, ValueError) as e:
            log.error("replay snapshot not used (%s); the replay memory starts empty", e)
            return
        log.info("replay memory restored: %d transitions", n)

    def save(self, final: bool = False, name: str | None = None, background: bool = False) -> str:
        """A checkpoint (with the replay snapshot, with --dqn.replay_snapshot); periodic ones in the background."""
        name, state = name or self.run_state.periodic_name(self.trainer.updates), self.state_dict()
        arrays = self.replays.replay_arrays(streamed=True) if self.replays is not None else None
        return self.run_state.save(name, state, arrays, final, background)

    def due(self, now: float) -> bool:
        """Whether a periodic one is due (--run.checkpoint_interval_s since the last, none being written)."""
        return now - self.last >= self.interval_s and not self.run_state.writer.busy

    def periodic(self, now: float) -> None:
        """A periodic checkpoint, written in the background; the time trained so far banked first."""
        self.run_state.bank_time()
        self.save(background=True)
        self.last = now

    def figures(self) -> dict:
        return {"run/checkpoint_failures": self.run_state.writer.failures}
