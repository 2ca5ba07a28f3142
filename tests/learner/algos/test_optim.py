"""The optimizers' one-pass steps (learner/algos/optim.py): the same numbers as torch's step per
parameter, and a checkpoint of either resumes with the step this build makes."""
import copy

import pytest
import torch

from learner.algos import optim
from learner.algos.dqn.networks import DuelingQNetwork


def _net():
    torch.manual_seed(3)
    return DuelingQNetwork("mnih2013", 4, 60, 80, 3)


def _steps(net, optimizer, n=3, clip=1e-3):
    gen = torch.Generator().manual_seed(5)
    for _ in range(n):
        x = torch.randint(0, 255, (8, 4, 60, 80), dtype=torch.uint8, generator=gen)
        optim.step(optimizer, net(x).pow(2).mean(), 1e-3, clip)


@pytest.mark.parametrize("kind", ["adam", "rmsprop"])
def test_the_one_pass_step_computes_what_a_step_per_parameter_computes(kind):
    ours, theirs = _net(), _net()
    mine = optim.adam(ours.parameters(), 1e-3, 1e-8) if kind == "adam" else optim.rmsprop(ours.parameters(), 1e-3, 0.99, 1e-6)
    per = (torch.optim.Adam(theirs.parameters(), lr=1e-3, eps=1e-8, foreach=False) if kind == "adam"
           else torch.optim.RMSprop(theirs.parameters(), lr=1e-3, alpha=0.99, eps=1e-6, foreach=False))
    assert mine.param_groups[0]["fused" if kind == "adam" else "foreach"] is True
    _steps(ours, mine)
    _steps(theirs, per)  # clip 1e-3: most gradient elements are clipped, so the clipping is exercised
    for (name, a), b in zip(ours.named_parameters(), theirs.parameters()):
        assert torch.allclose(a, b, rtol=1e-5, atol=1e-6), name


def test_a_checkpoint_of_a_step_per_parameter_resumes_in_one_pass_with_its_moments():
    old_net, net = _net(), _net()
    old = torch.optim.Adam(old_net.parameters(), lr=1e-3, eps=1e-8, foreach=False)  # as older builds made it
    _steps(old_net, old)
    net.load_state_dict(old_net.state_dict())
    mine = optim.adam(net.parameters(), 1e-3, 1e-8)
    optim.load(mine, copy.deepcopy(old.state_dict()))
    assert mine.param_groups[0]["fused"] is True and not mine.param_groups[0]["foreach"]  # its own step, not the saved one
    for a, b in zip(old.state.values(), mine.state.values()):
        assert torch.equal(a["exp_avg"], b["exp_avg"]) and torch.equal(a["exp_avg_sq"], b["exp_avg_sq"])
        assert float(a["step"]) == float(b["step"]) == 3.0
    _steps(old_net, old, n=1)
    _steps(net, mine, n=1)  # and it carries on as the old one would have
    for a, b in zip(old_net.parameters(), net.parameters()):
        assert torch.allclose(a, b, rtol=1e-5, atol=1e-6)


def test_a_checkpoint_for_other_parameter_groups_is_refused_by_torch():
    a, b = _net(), _net()
    two = torch.optim.Adam([{"params": list(a.parameters())[:2]}, {"params": list(a.parameters())[2:]}])
    with pytest.raises(ValueError):
        optim.load(optim.adam(b.parameters(), 1e-3, 1e-8), two.state_dict())
