"""The replay memory a run's settings ask for, built: the frames on the host (replay.py), packed
(--dqn.replay_compress, compressed_replay.py) or on the learner's device (--dqn.replay_device
learner, device_replay.py), with prioritized replay's priorities (--dqn.prioritized,
priorities.py) or without. Settings that do not go together, and a memory that does not fit
where it is asked to live, are ConfigErrors that say what to change.
"""
from __future__ import annotations

from common import devices
from common.config import ConfigError
from learner.algos.dqn.compressed_replay import CompressedReplayMemory
from learner.algos.dqn.config import DQNConfig
from learner.algos.dqn.device_replay import DeviceReplayMemory
from learner.algos.dqn.priorities import Priorities
from learner.algos.dqn.replay import ReplayMemory
from protos.experience import ObsSpec


def build_replay(d: DQNConfig, spec: ObsSpec, seed: int, resolved: devices.Resolved) -> ReplayMemory:
    """resolved: the learner's device (where --dqn.replay_device learner puts the frames)."""
    on_device = d.replay_device == "learner"
    if d.actor_priorities and not d.prioritized:
        raise ConfigError("--dqn.actor_priorities gives prioritized replay its first priorities: "
                          "add --dqn.prioritized true")
    if on_device and d.replay_compress != "none":
        raise ConfigError("--dqn.replay_compress packs frames on the host: it does not go with "
                          "--dqn.replay_device learner (pick one)")
    try:
        if on_device:
            return DeviceReplayMemory(d.replay_capacity, spec.history, (spec.height, spec.width),
                                      spec.frames_per_step, seed=seed, device=resolved.device,
                                      priorities=priorities(d))
        if d.replay_compress != "none":
            return CompressedReplayMemory(d.replay_capacity, spec.history, (spec.height, spec.width),
                                          spec.frames_per_step, seed=seed, priorities=priorities(d),
                                          codec=d.replay_compress)
        return ReplayMemory(d.replay_capacity, spec.history, (spec.height, spec.width),
                            spec.frames_per_step, seed=seed, priorities=priorities(d))
    except (MemoryError, RuntimeError) as e:  # torch's allocators raise RuntimeErrors (CUDA's: OutOfMemoryError)
        if isinstance(e, RuntimeError) and "alloc" not in str(e).lower() and "out of memory" not in str(e).lower():
            raise
        gib = d.replay_capacity * spec.frames_per_step * 1.25 * spec.height * spec.width / 2**30
        where = f"{resolved.device}'s memory" if on_device else "this machine's memory"
        raise ConfigError(f"a replay memory of {d.replay_capacity:,} transitions needs about {gib:.1f} GiB "
                          f"of frames, more than {where} can give; lower --dqn.replay_capacity"
                          + (" or keep the frames on the host (--dqn.replay_device host)" if on_device else "")) from None


def priorities(d: DQNConfig) -> Priorities | None:
    """Prioritized replay's priorities (--dqn.prioritized), or None."""
    return Priorities(d.replay_capacity, d.priority_alpha, d.priority_eps) if d.prioritized else None
