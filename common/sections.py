"""The sections every run's config has: the game and its preprocessing ([env]), the network
([net]), the run ([run]), where the learner listens ([service]), the policy service ([policy]) and
a group of learners ([group]). Every field's help becomes its `--section.field` flag's `--help`
(common/flags.py); an algorithm's own section is registered by its folder (common/config.py)."""
from __future__ import annotations

from dataclasses import dataclass

from common.section import Section, opt

EVAL_SEED = 12345  # evaluation games are seeded with run.seed + this, every epoch alike
EVAL_EPSILON = 0.05  # thesis 5.4: the exploration of an evaluated epsilon-greedy policy (a policy client's default)


@dataclass
class EnvConfig(Section):
    """The game and the thesis's preprocessing (section 5.2, "Applied Preprocessing")."""

    scenario: str = opt("deathmatch", "bundled ViZDoom scenario name (deathmatch, basic, defend_the_center, ...) or a path to a .cfg")
    screen: str = opt("RES_160X120", "ViZDoom screen resolution; the thesis uses the smallest, 160x120 (5.2)")
    downsample: int = opt(2, "average-pool factor applied to the grayscale screen: 160x120 -> 80x60 (5.2)", min=1, max=8)
    grayscale: str = opt("average", "how frames become gray: average of the RGB channels (thesis 5.2), or engine: ViZDoom's GRAY8 luminance (cheaper on the actors, not the thesis's)", ["average", "engine"])
    delta_frames: bool = opt(False, "feed the difference to the previous frame instead of the frame (5.2)")
    history: int = opt(6, "frames stacked into one observation (5.4: history 6)", min=1, max=64)
    action_repeat: int = opt(6, "frames the chosen action is repeated while the next stack is collected (5.2)", min=1, max=1000)
    frame_skip: int = opt(1, "game tics per rendered frame (thesis 1; 4 is the other common setting)", min=1, max=1000)
    first_stack: str = opt("random", "how an episode's first stack is filled: random: played with one random action (5.2); pad: copies of the first frame, so the agent acts from the first tic (as the policy service's sessions do)", ["random", "pad"])
    max_episode_frames: int = opt(10_000, "time limit in frames (thesis: 10^4 time steps); a time-out truncates, it is not terminal; 0 = scenario's own timeout only", min=0)
    reward_clip: str = opt("sign", "reward normalization of each agent step's summed reward: sign(r) (5.2) or none", ["sign", "none"])
    reward_scale: float = opt(1.0, "factor on each agent step's reward after --env.reward_clip (1 in the thesis; 0.01 with reward_clip none keeps basic's kill, tic and missed-shot costs apart)", min=0.0)
    ammo_cost: float = opt(0.0, "reward subtracted per round of ammunition spent, after --env.reward_scale (not in the thesis; Lample and Chaplot 2017 shape Doom rewards so): a missed shot costs at once, not only when the ammunition runs out; the raw score stays the game's; 0 = off", min=0.0)
    buttons: list = opt([], "ViZDoom buttons, one action each; empty = thesis's 7 for deathmatch, the .cfg's own otherwise")


@dataclass
class NetConfig(Section):
    """The convolutional Q-network (thesis 4.1 and its source, Mnih et al. 2013)."""

    arch: str = opt("mnih2013", "mnih2013: conv16 8x8/4, conv32 4x4/2, fc256 (the thesis's two-layer CNN); nature: conv32/64/64, fc512", ["mnih2013", "nature"])


@dataclass
class RunConfig(Section):
    """The run: budget, seeds, where things go."""

    algo: str = opt("dqn", "learning algorithm: dqn (thesis 4.1), a3c (LSTM-A3C, thesis 4.2), random (no training: the uniform random policy evaluated each epoch as a baseline), or one a plugin registers (common/plugins.py)")
    seed: int = opt(1, "the run's seed: the learner's, its evaluations', and the one each actor it welcomes is given (a seed of its own, drawn from this one)")
    epochs: int = opt(20, "training epochs (5.4)", min=1)
    epoch_observations: int = opt(0, "observations (agent steps) per epoch; 0 = the algorithm's (thesis 5.4: 5*10^4 for DQN, 8*10^5 for A3C)", min=0)
    total_observations: int = opt(0, "stop after this many observations; 0 = epochs * epoch_observations (only whole epochs are evaluated)", min=0)
    evaluate: bool = opt(True, "after each epoch, evaluate its frozen weights in a separate process (5.4)")
    eval_observations: int = opt(0, "observations per evaluation; 0 = the algorithm's (thesis 5.4: 10^4 for DQN, 10^5 for A3C)", min=0)
    run_root: str = opt("runs", "folder that holds run directories")
    checkpoint_interval_s: float = opt(300.0, "seconds between checkpoints (one is always written at the end)", min=1.0)
    when_done: str = opt("exit", "at the end of the budget: exit = exit 0 once the epochs' evaluations are done; serve = "
                         "tell the actors the run is over, then stay up, healthy, with the policy service (port P+3) "
                         "answering with the final weights until stopped: a learner under a restart policy or a "
                         "StatefulSet, which would otherwise start it again (a restarted one that finds its run over "
                         "does the same)", choices=["exit", "serve"])
    keep_checkpoints: int = opt(3, "periodic checkpoints kept on disk", min=0)
    publish_interval_s: float = opt(0.5, "seconds between weight broadcasts", min=0.01)
    progress_interval_s: float = opt(2.0, "seconds between progress lines and metric rows", min=0.1)
    chunk_steps: int = opt(8, "DQN: agent steps per experience message an actor sends (A3C sends rollouts of --a3c.rollout_steps)", min=1, max=1024)
    send_window: int = opt(2, "experience messages an actor may have in flight before the learner acknowledges one (bounds queued data, hence policy lag)", min=1, max=1024)
    games_per_actor: int = opt(1, "games each actor process plays side by side, their observation stacks stepped through one batched forward pass (thesis: one game per actor thread); each game is its own episode stream; the basic and deathmatch_a3c presets play 4", min=1, max=64)
    game_timeout_s: float = opt(30.0, "an actor's game that does not return from a step this long is killed and restarted; 0 = never", min=0.0)
    torch_threads: int = opt(0, "torch threads of the learner; 0 = the cores it may use (its CPU affinity and container quota; torch's own default counts the host's cores), less one for each actor doomfleet train starts beside it, at least 1. Actors and evaluators use 1 each", min=0, max=1024)
    device: str = opt("auto", "where the learner computes (its networks, optimizer, updates, and the policy service beside it): auto = CUDA when this torch sees a GPU, else the CPU (the log says which); cpu; cuda or cuda:N (an error at once where there is none). Actors always act on the CPU")
    amp: bool = opt(False, "on CUDA: the update's forward passes in bfloat16 autocast (A3C's LSTM stays float32), TF32 for what stays float32, and for DQN cuDNN's autotuned kernels (losses and optimizer state stay float32); the CPU keeps exact float32 whatever this says")
    prefetch: str = opt("auto", "DQN: sample the next batch and start its copy to the device while the current update runs: auto = on a CUDA device only (on the CPU it would only move the same work around), on, off", ["auto", "on", "off"])
    keep_heap: bool = opt(True, "the learner keeps the memory torch frees for its next batch instead of handing it back to the kernel (glibc's malloc thresholds raised), so the next update of the same shapes does not fault its pages in again; false = the C library's defaults")


@dataclass
class ServiceConfig(Section):
    """Where the learner listens. Actors need only the control address."""

    host: str = opt("127.0.0.1", "interface the learner binds; 0.0.0.0 for actors on other machines")
    port: int = opt(5555, "control port (ROUTER); experience is port+1 (PULL), weights port+2 (PUB), policy service port+3 (ROUTER)", min=1, max=65532)
    policy_service: bool = opt(True, "answer PolicyClient requests on port+3 with the latest weights (doomfleet_client)")
    max_message_mb: int = opt(64, "largest message accepted on any bound socket, MiB", min=1, max=1024)
    rcvhwm: int = opt(4, "experience messages queued at the learner before actors block (small: queued data ages, raising policy lag)", min=1, max=100000)
    actor_timeout_s: float = opt(10.0, "an actor silent this long is counted as gone", min=0.5)
    keys: str = opt("", "folder of the learner's CURVE keys (OUT/learner from `doomfleet keys OUT`): every socket authenticated and encrypted; only listed actors and clients get in")
    authorized: str = opt("", "folder of the public keys admitted (actorN.key, clientN.key); empty = the keys folder's authorized/. For a Secret of them mounted whole (Kubernetes): a key added to it is mounted at the next start")
    insecure: bool = opt(False, "allow binding beyond loopback without --service.keys (a trusted network only)")
    decode_threads: int = opt(0, "threads that read and decode experience off the learner's loop: 0 = the loop does it (the default); 1 = one thread reads and decodes; N > 1 = one reads, N decode, each actor's chunks on one of them, in order (what each gains: BENCHMARKS.md, The learner on a device)", min=0, max=64)
    metrics_port: int = opt(0, "HTTP port for Prometheus metrics (/metrics) and health (/healthz: the loop turns; /readyz: actors can join), on --service.host; 0 = none", min=0, max=65535)


@dataclass
class GroupConfig(Section):
    """Several learners that take every update together (learner/algos/group.py,
    learner/lockstep.py). One learner (learners 1) is a single learner as it always was."""

    learners: int = opt(1, "learner processes (ranks) of the group; every update averages their gradients over torch.distributed (gloo on CPUs, NCCL on GPUs), so all hold the same weights; each serves its own actors and, for DQN, keeps their replay (a shard). torchrun's WORLD_SIZE sets it where this is 1", min=1, max=1024)
    rank: int = opt(-1, "this learner's rank, 0 to learners - 1; -1 = torchrun's RANK, else 0. Rank 0 writes the run's records and checkpoints", min=-1, max=1023)
    rendezvous: str = opt("", "where the ranks meet: tcp://HOST:PORT of rank 0 (a port of its own), or file://PATH on a shared filesystem; empty = torchrun's MASTER_ADDR and MASTER_PORT, else tcp://127.0.0.1:(--service.port + 9)")
    port_stride: int = opt(10, "rank r binds --service.port + r * port_stride (and its metrics port likewise): ranks on one host need ports of their own; 0 where each rank has an address of its own (a StatefulSet's pods)", min=0, max=1000)
    addresses: str = opt("tcp://127.0.0.1:{port}", "where actors reach each rank: a template of its {rank} and its control port {port} (--service.port + rank * port_stride), e.g. tcp://learner-{rank}.learner:{port} for a StatefulSet's pods, or one address per rank, comma-separated (tcp://gpu1:5555,tcp://gpu2:5555). Rank 0 sends each new actor to the rank with the fewest, so actors need rank 0's address only")
    restarts: int = opt(3, "doomfleet learner --group.learners K on one host runs its ranks under torchrun: how many times the group is started again after a rank fails", min=0, max=1000)
    timeout_s: float = opt(300.0, "how long a rank waits for the others, to meet and at each collective, before it gives up (and exits: the launcher starts the group again)", min=1.0)


@dataclass
class PolicyConfig(Section):
    """The policy service (beside the learner on port+3, or `doomfleet serve`): dynamic batching
    and sessions."""

    max_batch: int = opt(64, "observations answered by one forward pass at most", min=1, max=4096)
    max_wait_ms: float = opt(2.0, "how long the first request of a batch waits for other clients' requests", min=0.0, max=1000.0)
    batching: bool = opt(True, "dynamic batching; false: one forward pass per request (for comparison)")
    session_timeout_s: float = opt(300.0, "idle sessions (LSTM state, history stack) are freed after this", min=0.1)
    max_sessions: int = opt(10_000, "sessions kept at most; the longest idle goes first", min=1)
    max_message_mb: int = opt(64, "largest request accepted, MiB", min=1, max=1024)


BUILT_IN = {"env": EnvConfig, "net": NetConfig, "run": RunConfig, "service": ServiceConfig, "policy": PolicyConfig,
            "group": GroupConfig}
