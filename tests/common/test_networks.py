"""The Q-networks: shapes on thesis-sized inputs, and the wire form of their weights."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from common.networks import ARCHS, QNetwork, build_network, load_arrays, to_arrays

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
    with pytest.raises(ValueError, match="head one of q, dueling, lstm_actor_critic"):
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
