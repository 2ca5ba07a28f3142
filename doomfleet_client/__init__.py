"""A light client of the doomfleet policy service: numpy, pyzmq, msgpack and lz4, no torch.

    from doomfleet_client import PolicyClient

    client = PolicyClient("tcp://127.0.0.1:5558")   # a learner's port P+3, or `doomfleet serve`
    client.info()                                   # algorithm, weights version, obs spec, actions
    r = client.act(stack)                           # a preprocessed (history, h, w) uint8 stack
    r["action"], r.get("q"), r.get("probs"), r.get("value")
    client.act_batch(stacks)                        # (n, history, h, w): one request, n answers
    with client.session() as s:                     # recurrent policies, raw screens
        s.act(screens)                              # a ViZDoom screen buffer, or the screens of one step
        s.reset()                                   # a new episode
"""
from doomfleet_client.client import PolicyClient, PolicyServerError, Session

__all__ = ["PolicyClient", "PolicyServerError", "Session"]
