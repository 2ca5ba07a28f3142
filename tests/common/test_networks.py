"""The trunk and the registry of heads (with DQN's Q-network as the example: shapes on
thesis-sized inputs), and the wire form of weights."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from common.networks import ARCHS, ConvTrunk, build_network, head, known_heads, load_arrays, register_head, to_arrays, unregister_head
from learner.algos.dqn.networks import QNetwork

HISTORY, HEIGHT, WIDTH, N_ACTIONS = 6, 60, 80, 7


@pytest.fixture(scope="module", params=sorted(ARCHS))
def arch(request):
    return request.param


def _net(arch, seed=0):
    torch.manual_seed(seed)
    return QNetwork(arch, HISTORY, HEIGHT, WIDTH, N_ACTIONS)


def _frames(batch, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 256, (batch, HISTORY, HEIGHT, WIDTH), dtype=torch.uint8, generator=g)


def test_both_thesis_archs_exist():
    assert {"mnih2013", "nature"} <= set(ARCHS)


@pytest.mark.parametrize("batch", [1, 5])
def test_q_values_have_one_column_per_action(arch, batch):
    net = _net(arch)
    with torch.no_grad():
        q = net(_frames(batch))
    assert q.shape == (batch, N_ACTIONS)
    assert q.dtype == torch.float32
    assert torch.isfinite(q).all()


def test_uint8_input_is_scaled_to_unit_range_inside_the_network(arch):
    net = _net(arch)
    x = _frames(2)
    with torch.no_grad():
        by_hand = net.head(net.trunk.fc(net.trunk.conv(x.float() / 255.0)))
        torch.testing.assert_close(net(x), by_hand)
        assert not torch.allclose(net(x), net.head(net.trunk.fc(net.trunk.conv(x.float()))))


def test_mnih2013_trunk_is_the_two_layer_cnn():
    net = _net("mnih2013")
    convs = [m for m in net.trunk.conv if isinstance(m, torch.nn.Conv2d)]
    assert [(c.out_channels, c.kernel_size, c.stride) for c in convs] == [(16, (8, 8), (4, 4)), (32, (4, 4), (2, 2))]
    assert net.trunk.out_dim == 256


def test_build_network_for_dqn(arch):
    net = build_network({"arch": arch, "head": "q", "history": HISTORY, "height": HEIGHT, "width": WIDTH,
                         "n_actions": N_ACTIONS})
    assert isinstance(net, QNetwork)
    with torch.no_grad():
        assert net(_frames(1)).shape == (1, N_ACTIONS)
    with pytest.raises(ValueError, match=r"unknown head 'ppo'; known: .*q, dueling"):
        build_network({"arch": arch, "head": "ppo"})
    with pytest.raises(ValueError, match="lstm_size must be"):  # a recurrent head needs its size
        build_network({"arch": arch, "head": "lstm_actor_critic", "history": HISTORY, "height": HEIGHT,
                       "width": WIDTH, "n_actions": N_ACTIONS})


def test_to_arrays_gives_float32_numpy_for_every_state_entry(arch):
    net = _net(arch)
    arrays = to_arrays(net)
    assert set(arrays) == set(net.state_dict())
    for k, v in net.state_dict().items():
        assert isinstance(arrays[k], np.ndarray) and arrays[k].dtype == np.float32
        assert arrays[k].shape == tuple(v.shape)


def test_to_arrays_load_arrays_round_trip(arch):
    src, dst = _net(arch, seed=1), _net(arch, seed=2)
    x = _frames(3)
    with torch.no_grad():
        assert not torch.allclose(src(x), dst(x))
    load_arrays(dst, to_arrays(src))
    for k, v in src.state_dict().items():
        assert torch.equal(dst.state_dict()[k], v)
    with torch.no_grad():
        assert torch.equal(src(x), dst(x))


def test_loaded_weights_do_not_alias_the_arrays(arch):
    dst = _net(arch, seed=2)
    arrays = {k: v.copy() for k, v in to_arrays(_net(arch, seed=1)).items()}
    load_arrays(dst, arrays)
    name = next(iter(arrays))
    before = dst.state_dict()[name].clone()
    arrays[name][...] = 0
    assert torch.equal(dst.state_dict()[name], before)


def test_read_only_arrays_as_decoded_from_the_wire_load(arch):
    arrays = to_arrays(_net(arch, seed=1))
    ro = {}
    for k, v in arrays.items():
        a = np.frombuffer(v.tobytes(), dtype=np.float32).reshape(v.shape)
        assert not a.flags.writeable
        ro[k] = a
    dst = _net(arch, seed=2)
    load_arrays(dst, ro)
    assert all(torch.equal(dst.state_dict()[k], torch.from_numpy(arrays[k])) for k in arrays)


def _unchanged(net, snapshot):
    return all(torch.equal(v, snapshot[k]) for k, v in net.state_dict().items())


def test_load_arrays_rejects_missing_names(arch):
    net = _net(arch)
    snapshot = {k: v.clone() for k, v in net.state_dict().items()}
    arrays = to_arrays(_net(arch, seed=1))
    arrays.pop(sorted(arrays)[0])
    with pytest.raises(ValueError, match="missing"):
        load_arrays(net, arrays)
    assert _unchanged(net, snapshot)


def test_load_arrays_rejects_unexpected_names(arch):
    net = _net(arch)
    arrays = to_arrays(_net(arch, seed=1))
    arrays["extra.weight"] = np.zeros(3, np.float32)
    with pytest.raises(ValueError, match="unexpected"):
        load_arrays(net, arrays)


def test_load_arrays_rejects_wrong_shapes(arch):
    net = _net(arch)
    snapshot = {k: v.clone() for k, v in net.state_dict().items()}
    arrays = to_arrays(_net(arch, seed=1))
    arrays["head.weight"] = np.zeros((N_ACTIONS + 1, net.trunk.out_dim), np.float32)
    with pytest.raises(ValueError, match="head.weight"):
        load_arrays(net, arrays)
    assert _unchanged(net, snapshot)
    arrays = to_arrays(_net(arch, seed=1))
    arrays["head.bias"] = arrays["head.bias"].reshape(1, -1)
    with pytest.raises(ValueError, match="head.bias"):
        load_arrays(net, arrays)


def test_weights_of_a_network_for_other_actions_do_not_fit(arch):
    other = QNetwork(arch, HISTORY, HEIGHT, WIDTH, N_ACTIONS + 2)
    with pytest.raises(ValueError):
        load_arrays(_net(arch), to_arrays(other))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_load_arrays_rejects_non_finite_values(arch, bad):
    net = _net(arch)
    snapshot = {k: v.clone() for k, v in net.state_dict().items()}
    arrays = {k: v.copy() for k, v in to_arrays(_net(arch, seed=1)).items()}
    arrays["trunk.fc.0.weight"].flat[7] = bad
    with pytest.raises(ValueError, match="non-finite"):
        load_arrays(net, arrays)
    assert _unchanged(net, snapshot)


class Tiny(torch.nn.Module):
    """A head of a test's own, with a size of its own in the description."""

    def __init__(self, arch, history, height, width, n_actions, width_of_head: int, normalize_input=False):
        super().__init__()
        self.trunk = ConvTrunk(arch, history, height, width, normalize_input)
        self.out = torch.nn.Linear(self.trunk.out_dim, width_of_head * n_actions)


def test_a_registered_head_is_built_from_its_description_with_the_sizes_it_declares():
    register_head("tiny", Tiny, object, sizes=("width_of_head",))
    try:
        desc = {"arch": "mnih2013", "head": "tiny", "history": HISTORY, "height": HEIGHT, "width": WIDTH,
                "n_actions": N_ACTIONS}
        with pytest.raises(ValueError, match="width_of_head must be"):
            build_network(desc)
        net = build_network({**desc, "width_of_head": 2, "normalize_input": True})
        assert isinstance(net, Tiny) and net.out.out_features == 2 * N_ACTIONS and net.trunk.norm is not None
        assert "tiny" in known_heads() and head("tiny").acting is object
        register_head("tiny", Tiny, object, sizes=("width_of_head",))  # the same again: no change
        with pytest.raises(ValueError, match="registered already"):
            register_head("tiny", QNetwork, object)
    finally:
        unregister_head("tiny")
    with pytest.raises(ValueError, match="unknown head 'tiny'"):
        build_network({**desc, "width_of_head": 2})
    for bad in ({**desc, "head": None}, {**desc, "head": ["q"]}):  # a hostile description: refused, never looked up
        with pytest.raises(ValueError, match="bad network description"):
            build_network(bad)


# -- normalize_input (--dqn. and --a3c.): running per-pixel statistics, sent with the weights -------------------
def _normalizing(seed=0):
    torch.manual_seed(seed)
    return build_network({"arch": "mnih2013", "head": "q", "history": HISTORY, "height": HEIGHT, "width": WIDTH,
                          "n_actions": N_ACTIONS, "normalize_input": True})


def test_the_thesis_network_has_no_input_statistics():
    net = build_network({"arch": "mnih2013", "head": "q", "history": HISTORY, "height": HEIGHT, "width": WIDTH,
                         "n_actions": N_ACTIONS})
    assert not any(k.startswith("trunk.norm") for k in net.state_dict())


def test_input_statistics_are_the_mean_and_variance_of_every_frame_observed():
    net = _normalizing()
    batches = [_frames(n, seed=n) for n in (5, 17, 2)]
    for b in batches:
        net.trunk.observe(b)
    seen = torch.cat(batches).double() / 255.0
    norm = net.trunk.norm
    assert float(norm.count) == len(seen)
    np.testing.assert_allclose(norm.mean.numpy(), seen.mean(0).numpy(), atol=1e-5)
    np.testing.assert_allclose(norm.var.numpy(), seen.var(0, unbiased=False).numpy(), atol=1e-5)


def test_only_observe_changes_the_statistics():
    """A forward pass, with gradients (an update's) or without (a target's, acting), leaves them."""
    net = _normalizing()
    net.trunk.observe(_frames(4))
    before = {k: v.clone() for k, v in net.state_dict().items()}
    net(_frames(4, seed=1)).sum().backward()
    with torch.no_grad():
        net(_frames(4, seed=2))
    with torch.inference_mode():
        net(_frames(4, seed=3))
    assert all(torch.equal(v, before[k]) for k, v in net.state_dict().items() if k.startswith("trunk.norm"))


def test_inputs_are_normalized_and_clipped_as_the_protocol_says():
    net = _normalizing()
    for seed in range(3):
        net.trunk.observe(_frames(8, seed=seed))
    norm, frames = net.trunk.norm, _frames(3, seed=9)
    x = frames.float() / 255.0
    expected = ((x - norm.mean) / torch.sqrt(norm.var + 1e-5)).clamp(-5, 5)
    net.eval()
    with torch.no_grad():
        np.testing.assert_allclose(net.trunk.norm(frames).numpy(), expected.numpy(), rtol=1e-6, atol=1e-6)
        expected_q = net.head(net.trunk.fc(net.trunk.conv(expected)))
        np.testing.assert_allclose(net(frames).numpy(), expected_q.numpy(), rtol=1e-5, atol=1e-6)


def test_input_statistics_travel_with_the_weights():
    trained, fresh = _normalizing(), _normalizing(seed=1)
    trained.trunk.observe(_frames(6))
    load_arrays(fresh, to_arrays(trained))
    trained.eval(), fresh.eval()
    with torch.no_grad():
        assert torch.equal(trained(_frames(2, seed=4)), fresh(_frames(2, seed=4)))


def test_hostile_statistics_give_finite_outputs():
    """A variance below zero (from a hostile or broken sender) is read as zero, not as NaN."""
    net = _normalizing()
    arrays = to_arrays(net)
    arrays["trunk.norm.var"] = np.full_like(arrays["trunk.norm.var"], -3.0)
    arrays["trunk.norm.mean"] = np.full_like(arrays["trunk.norm.mean"], 1e30)
    load_arrays(net, arrays)
    with torch.no_grad():
        assert torch.isfinite(net.eval()(_frames(2))).all()


@pytest.mark.parametrize("bad", [1, "yes", None])
def test_a_description_with_a_bad_normalize_input_is_refused(bad):
    with pytest.raises(ValueError, match="normalize_input"):
        build_network({"arch": "mnih2013", "head": "q", "history": HISTORY, "height": HEIGHT, "width": WIDTH,
                       "n_actions": N_ACTIONS, "normalize_input": bad})


@pytest.mark.parametrize("normalize_input", [False, True])
def test_networks_sharing_one_copy_of_the_inputs_compute_what_each_computes_alone(normalize_input):
    """DQN's online and target networks read the next states from one float copy
    (ConvTrunk.inputs): each gives its own answer on it, bit for bit, and neither writes to it."""
    torch.manual_seed(0)
    a, b = (QNetwork("mnih2013", 4, 60, 80, 3, normalize_input=normalize_input) for _ in range(2))
    x = torch.randint(0, 256, (5, 4, 60, 80), dtype=torch.uint8)
    if normalize_input:
        a.trunk.observe(x)
        b.trunk.observe(x[:2])  # statistics of their own
    shared = a.trunk.inputs(x)
    kept = shared.clone()
    with torch.no_grad():
        assert torch.equal(a(shared), a(x)) and torch.equal(b(shared), b(x))
    assert torch.equal(shared, kept) and torch.equal(shared, x.float())
    assert shared.is_contiguous(memory_format=torch.channels_last)
