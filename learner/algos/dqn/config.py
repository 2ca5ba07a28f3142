"""DQN's config section, [dqn]: `--dqn.field` flags, `cfg.dqn` (registered by plugin.py). The
thesis's values are the defaults; its optimiser settings are the ones every algorithm shares
(learner/algos/optim_config.py)."""
from __future__ import annotations

from dataclasses import dataclass

from common.config import EVAL_EPSILON, Section, opt
from learner.algos import optim_config as optimiser


@dataclass
class DQNConfig(Section):
    """DQN learning (thesis 4.1, 5.3, 5.4)."""

    replay_capacity: int = opt(10_000, "replay memory size in transitions (observations) (5.4)", min=1)
    batch_size: int = opt(64, "transitions sampled per update (5.4)", min=1, max=100000)
    gamma: float = opt(0.99, "discount factor", min=0.0, max=1.0)
    lr: float = optimiser.lr()
    lr_final: float = optimiser.lr_final()
    rmsprop_alpha: float = optimiser.rmsprop_alpha()
    rmsprop_eps: float = optimiser.rmsprop_eps()
    grad_clip: float = optimiser.grad_clip()
    learning_starts: int = opt(10_000, "observations collected before training and epsilon annealing start (5.4)", min=0)
    epsilon_start: float = opt(1.0, "exploration epsilon before and at the start of annealing (5.4)", min=0.0, max=1.0)
    epsilon_final: float = opt(0.1, "epsilon after annealing (5.4)", min=0.0, max=1.0)
    epsilon_anneal_frames: int = opt(2_000_000, "frames (time steps) over which epsilon anneals (5.4: 2*10^6)", min=0)
    eval_epsilon: float = opt(EVAL_EPSILON, "epsilon during evaluation (5.4)", min=0.0, max=1.0)
    target_update_period: int = opt(1, "updates between target-network syncs; 1 = every step as in the thesis (4.1)", min=1)
    replay_ratio: float = opt(1.0, "updates per observation received (4.1: one batch after each step); 0 = train as fast as possible, never throttle actors", min=0.0)
    n_step: int = opt(1, "n-step returns: rewards of up to n steps of an episode summed before the bootstrap (1: the thesis's one-step Q-learning; Rainbow uses 3); built when sampled, the replay keeps one-step transitions", min=1, max=100)
    loss: str = opt("mse", "TD loss: mse (Q-learning rule) or huber", ["mse", "huber"])
    double: bool = opt(False, "double DQN targets: the online network picks the next action, the target network values it (van Hasselt et al. 2016; not in the thesis)")
    dueling: bool = opt(False, "dueling head: Q = V + A - mean(A) over the same trunk (Wang et al. 2016; not in the thesis)")
    normalize_input: bool = opt(False, "each input pixel at its running mean and standard deviation, kept by the learner's updates and sent with the weights (as --a3c.normalize_input; not in the thesis); the target network gets them with its weights")
    optimizer: str = optimiser.optimizer("dqn")
    adam_eps: float = optimiser.adam_eps(1.5e-4, "Rainbow's 1.5e-4")
    replay_device: str = opt("host", "where the replay's uint8 frame ring lives: host (numpy, in the learner's memory) or learner (a tensor on --run.device: sampling a batch is one gather there and only indices cross to the GPU; it needs replay_capacity * frames per step * 1.25 * 4.8 KB of GPU memory)", ["host", "learner"])
    replay_compress: str = opt("none", "pack the replay's frames (lossless; on the host only) with zlib (smaller) or lz4 (cheaper to unpack when a batch is built); none stores them raw. What each keeps and costs: BENCHMARKS.md, Replay at scale", ["none", "lz4", "zlib"])
    prioritized: bool = opt(False, "prioritized replay (Schaul et al. 2016, proportional; not in the thesis): transitions drawn in proportion to (|TD error| + priority_eps)^priority_alpha, new ones at the largest priority seen, the loss weighted by importance weights")
    actor_priorities: bool = opt(False, "Ape-X (Horgan et al. 2018): each new transition's first priority is the actor's own one-step TD error |r + gamma max Q(s') - Q(s, a)| under the weights it acts with (a chunk's `priorities` array), not the largest priority seen; with --dqn.prioritized. Every actor then makes a forward pass on every step")
    priority_alpha: float = opt(0.6, "prioritized replay: how much priorities count (0 = uniform)", min=0.0, max=1.0)
    priority_beta: float = opt(0.4, "prioritized replay: the importance weights' exponent at the start, annealed to 1 over the run", min=0.0, max=1.0)
    priority_eps: float = opt(1e-6, "prioritized replay: added to |TD error|, so no transition is never drawn again", min=1e-12)
    replay_snapshot: bool = opt(False, "save the replay memory beside each checkpoint (its uint8 frames: the snapshot's size and time are in BENCHMARKS.md, Replay at scale) and restore it on --resume, so training goes on at once")
