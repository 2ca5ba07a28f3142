"""The optimiser settings every algorithm's config section shares, defined once: what
learner/algos/optim.py reads of a section (`optimizer`, `lr`, `lr_final`, `rmsprop_alpha`,
`rmsprop_eps`, `grad_clip`, `adam_eps`). A section lists each among its own fields, where its
flag goes in `--help`, made by the function of the same name; the defaults are the thesis's
(5.3, 5.4), and an algorithm passes its own where it has one (DQN's Adam epsilon).

No torch here: a section is read by processes that never train (`--help`, evaluators)."""
from __future__ import annotations

from common.config import opt


def lr(default: float = 2e-5):
    return opt(default, "RMSProp learning rate at the start, decayed linearly over training (5.4)", min=0.0)


def lr_final(default: float = 0.0):
    return opt(default, "learning rate at the end of training", min=0.0)


def rmsprop_alpha(default: float = 0.99):
    return opt(default, "RMSProp decay (5.4)", min=0.0, max=1.0)


def rmsprop_eps(default: float = 1e-6):
    return opt(default, "RMSProp epsilon, added to the root of the running mean square; keep it small: a large one "
               "(0.1 is Mnih et al. 2016's value, inside the root in TensorFlow) turns small gradients into plain "
               "SGD steps", min=0.0)


def grad_clip(default: float = 10.0):
    return opt(default, "clip every gradient element to [-c, c] (5.3); 0 disables", min=0.0)


def optimizer(section: str, default: str = "rmsprop"):
    """section: the one whose flags the help names (--dqn.rmsprop_*, ...)."""
    return opt(default, f"rmsprop (thesis 5.4, --{section}.rmsprop_*) or adam (Kingma & Ba 2015, "
               f"--{section}.adam_eps; not in the thesis)", ["rmsprop", "adam"])


def adam_eps(default: float, source: str = ""):
    """source: where the default comes from, for the help (Rainbow's, ...)."""
    return opt(default, "Adam's epsilon" + (f" ({source})" if source else ""), min=0.0)
