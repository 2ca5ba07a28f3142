"""The options of the commands other than training, typed like the training config
(common/config.py): each field is one `--field-name` flag with its help, bounds and choices, and
is checked the same way. Training's options are the config's sections (`--section.field`); the
policy service's batching and sessions are the config's [policy] section, shared by the learner's
policy service and `doomfleet serve`."""
from __future__ import annotations

from dataclasses import dataclass

from common.config import EVAL_EPSILON, EVAL_SEED, opt

PIN = ["auto", "none"]


@dataclass
class ActorOptions:
    """`doomfleet actor`: worker processes that join a learner."""

    learner: str = opt("", "the learner's control address, tcp://HOST:PORT", required=True)
    workers: int = opt(1, "actor processes to start", min=1, max=4096)
    seed: int = opt(-1, "base seed; worker i uses seed + 1000*(i+1); -1 = the seed the learner gives each worker (one of its own)")
    pin_cpus: str = opt("auto", "auto: pin each worker and its game engine to one core, round-robin over the cores "
                        "this process may use, unless they are shared with other containers (a CPU quota smaller "
                        "than them: --cpus, a Kubernetes CPU limit; or a container over the machine's every core, "
                        "compose's default): then none; none: never pin", PIN)
    keys: str = opt("", "this actor's CURVE key folder (OUT/actor1 from `doomfleet keys OUT`), for a learner "
                    "started with --service.keys")
    audit_dir: str = opt("", "append a digest of every transition sent to DIR/<actor id>.audit, to check a replay "
                         "snapshot against (common/audit.py)")
    nice: int = opt(0, "niceness of the workers and their game engines (0-19): above 0 they yield a core to "
                    "processes of normal priority, a learner on the same host among them", min=0, max=19)
    health_port: int = opt(0, "HTTP port for probes (0 = none): /healthz answers 200 while the supervisor runs; "
                           "/readyz 200 while every worker hears from its learner, else 503 and, worker by "
                           "worker, what is missing (a learner away, a key it does not list)", min=0, max=65535)
    health_host: str = opt("127.0.0.1", "interface for --health-port (0.0.0.0 for a Kubernetes probe)")
    when_done: str = opt("exit", "what the actor does when the learner says the run is over: exit (0; a Job's "
                         "pods complete) or wait (stay up, not ready, until stopped, then exit 0: a Deployment's "
                         "pods, which are restarted whenever they exit)", ["exit", "wait"])
    stale_s: float = opt(30.0, "/readyz says 503 once a worker has heard nothing from its learner for this long "
                         "(it hears a status reply to every heartbeat, each second)", min=1.0, max=3600.0)


@dataclass
class TrainOptions:
    """`doomfleet train`: the actors started beside the learner."""

    workers: int = opt(0, "actor processes to start; 0 = the algorithm's: one per core for dqn; for a3c 16 games, "
                       "the thesis's 16 learning threads (5.4), in 16 / --run.games_per_actor processes; with the "
                       "learner on a GPU, one per core but one for either", min=0, max=4096)
    pin_cpus: str = opt("auto", "auto: pin each actor (and its game engine) to one core, round-robin, unless the "
                      "cores are shared with other containers (a CPU quota smaller than them, or a container over "
                      "the machine's every core): then none; none: never pin", PIN)
    actor_nice: int = opt(10, "niceness of those actors and their game engines: every actor waits on the learner's "
                          "updates, so the learner goes first when both want a core; 0 = the same priority", min=0, max=19)
    seeds: int = opt(1, "train the same settings under this many seeds, one run after another: --run.seed, "
                     "--run.seed + 1, ...; each a run directory RUN/seed{s} under --run-dir RUN (default: a new one "
                     "under --run.run_root), then `doomfleet report` over them (RUN/report.md: the IQM over the seeds "
                     "with its 95%% interval, per epoch). The same command with --run-dir RUN carries on after a stop",
                     min=1, max=1000)


@dataclass
class ServeOptions:
    """`doomfleet serve`: where the policy service listens and what it serves (batching and
    sessions: the [policy] flags below)."""

    checkpoint: str = opt("", "a checkpoint file (RUN/checkpoints/*.pt), served as it is; or a run directory: its first checkpoint is waited for, then the newest served as the learner writes them (--follow-s); or give it as the first argument")
    follow_s: float = opt(10.0, "with a run directory: look for a newer checkpoint this often, in seconds (0: serve the first one only)", min=0.0)
    config: str = opt("", "the run's config.json; empty = the one beside the checkpoints folder")
    host: str = opt("127.0.0.1", "interface to bind (loopback by default)")
    port: int = opt(5558, "port to bind", min=1, max=65535)
    keys: str = opt("", "CURVE: the policy service's key folder (OUT/policy from `doomfleet keys OUT`: a pair of its "
                    "own, so this host never holds the learner's secret key); only its authorized clients get in")
    insecure: bool = opt(False, "allow a non-loopback --host without --keys (a trusted network only)")
    torch_threads: int = opt(1, "torch threads for the forward pass", min=1, max=1024)
    device: str = opt("cpu", "where the forward passes run: cpu (the default: a few clients' batches answer sooner there than after a copy to a GPU and back); cuda or cuda:N (an error at once where there is none); auto = CUDA when this torch sees a GPU. A checkpoint of any device serves on any")
    seed: int = opt(0, "seed of the served policy's sampling and exploration")


@dataclass
class PlayOptions:
    """`doomfleet play`: a game here, driven by a policy service through the client."""

    server: str = opt("", "tcp://HOST:PORT of a learner's policy port (P+3) or `doomfleet serve`")
    model: str = opt("", "or an exported agent's folder (`doomfleet export`), played here by LocalPolicy, no server")
    episodes: int = opt(3, "episodes to play", min=1)
    seed: int = opt(7, "seed of the game here")
    epsilon: float = opt(EVAL_EPSILON, "exploration of an epsilon-greedy policy (thesis 5.4); a sampling policy "
                         "ignores it", min=0.0, max=1.0)
    timeout_s: float = opt(5.0, "seconds to wait for each answer before retrying", min=0.01)
    keys: str = opt("", "this client's CURVE key folder (OUT/client1)")
    server_key: str = opt("learner.key", "the file in --keys with the server's public key: learner.key for a "
                          "learner's policy port, policy.key for `doomfleet serve --keys OUT/policy`")


@dataclass
class WatchOptions:
    """`doomfleet watch`: record episodes played by a checkpoint."""

    out: str = opt("episode.mp4", "video to write: .mp4 or .gif")
    episodes: int = opt(1, "episodes to record", min=1)
    config: str = opt("", "the run's config.json; empty = the one beside the checkpoints folder")
    seed: int = opt(7, "seed of the game")
    epsilon: float = opt(-1.0, "exploration of an epsilon-greedy policy; -1 = the run's evaluation epsilon (DQN's --dqn.eval_epsilon)", min=-1.0,
                         max=1.0)
    scale: int = opt(1, "enlarge each frame this many times (1: the game's resolution)", min=1, max=16)


@dataclass
class EvaluateOptions:
    """`doomfleet evaluate`: play a checkpoint's frozen weights, or the random policy, and write
    the scores and behaviour statistics (what the learner runs after each epoch)."""

    config: str = opt("", "the run's config.json (its env settings are used); not with --model")
    out: str = opt("", "JSON file to write (atomically)", required=True)
    checkpoint: str = opt("", "a learner checkpoint; without it, or with --random, play uniformly at random")
    model: str = opt("", "or an exported agent's folder (`doomfleet export`), played by LocalPolicy (its "
                     "config.json gives the game's settings)")
    random: bool = opt(False, "the random-policy baseline")
    observations: int = opt(0, "agent steps to evaluate on (thesis 5.4: 10^4 for DQN); 0 = give --episodes", min=0)
    episodes: int = opt(0, "or a number of episodes", min=0)
    epsilon: float = opt(-1.0, "exploration of an epsilon-greedy policy; -1 = the config's evaluation epsilon (DQN's --dqn.eval_epsilon)",
                         min=-1.0, max=1.0)
    seed: int = opt(EVAL_SEED, "seed of the evaluation games")


@dataclass
class ExportOptions:
    """`doomfleet export CHECKPOINT OUT`: what goes into the folder besides the model."""

    config: str = opt("", "the run's config.json; empty = the one beside the checkpoints folder")
    episodes: int = opt(10, "evaluation episodes of the exported model, for results.json and the model card", min=1)
    seed: int = opt(EVAL_SEED, "seed of the evaluation games (and of the stacks the export is checked on)")
    epsilon: float = opt(-1.0, "exploration of an epsilon-greedy policy in the evaluation; -1 = the run's "
                         "(DQN's --dqn.eval_epsilon)", min=-1.0, max=1.0)
    video: bool = opt(True, "record one more episode as replay.mp4")
    push: str = opt("", "a Hugging Face Hub repository (USER/NAME) to upload the folder to; needs a token "
                    "(HF_TOKEN, or `hf auth login`)")


@dataclass
class ReportOptions:
    """`doomfleet report RUN_DIR ...`: where the figure and the table go."""

    out: str = opt("report.png", "the figure to write (PNG)")
    table: str = opt("", "also write the markdown table here; empty = beside the figure")


@dataclass
class AuditOptions:
    """`doomfleet audit RUN_DIR AUDIT_DIR`: how to print the counts."""

    json: bool = opt(False, "print the counts as one JSON object")


@dataclass
class KeysOptions:
    """`doomfleet keys OUT`: how many key pairs to make."""

    actors: int = opt(1, "actor key pairs (one per actor machine)", min=0, max=10_000)
    clients: int = opt(1, "policy client key pairs", min=0, max=10_000)
    add_actors: int = opt(0, "instead: add this many actor pairs to an existing OUT, for its learner key, numbered "
                          "after the ones OUT/learner/authorized lists; then give the learner the new public keys and "
                          "restart it", min=0, max=10_000)
    add_clients: int = opt(0, "instead: add this many policy client pairs to an existing OUT (as --add-actors)",
                           min=0, max=10_000)
