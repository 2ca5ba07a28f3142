"""The policy service, a role of its own: answers PolicyClient requests (doomfleet_client) with
a policy's actions, from the same acting step actors use (common/acting.py).

It runs beside a learner, as a hook that takes each weights broadcast (`serving.hook`), or
alone from a checkpoint (`doomfleet serve`, `serving.from_checkpoint`). It imports neither
the learner nor the actor.
"""
from __future__ import annotations


def from_checkpoint(checkpoint: str, config_path: str, cfg=None, seed: int = 0, device=None):
    """A PolicyServer for a learner checkpoint and its run's config.json (`doomfleet serve`);
    `cfg` is a common.config.PolicyConfig (batching and sessions); `device` a torch.device (the
    CPU by default; a checkpoint of any device loads on any)."""
    from common.checkpoint import load_file, network_weights
    from common.config import Config, load_json
    from common.scenario import button_names
    from serving.server import PolicyServer

    state = load_file(checkpoint)
    algo, net, weights = network_weights(state)
    run = Config.from_dict(load_json(config_path), only_known=True)
    server = PolicyServer(run.env, algo, net, button_names(run.env), cfg, seed=seed, device=device)
    server.set_weights(int(state.get("counters", {}).get("version", 0)), weights)
    return server
