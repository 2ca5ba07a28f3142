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

    from doomfleet_client import LocalPolicy        # an agent `doomfleet export` wrote, run here
    policy = LocalPolicy("OUT/")                    # with onnxruntime (no torch): the same calls
"""
from doomfleet_client.client import PolicyClient, PolicyServerError, Session

__all__ = ["LocalPolicy", "ModelFolderError", "PolicyClient", "PolicyServerError", "Session"]


def __getattr__(name: str):
    """LocalPolicy and its error are imported when first asked for: a client that only queries a
    server never loads the preprocessing or onnxruntime."""
    if name in ("LocalPolicy", "ModelFolderError"):
        from doomfleet_client import local

        return getattr(local, name)
    raise AttributeError(f"module 'doomfleet_client' has no attribute {name!r}")
