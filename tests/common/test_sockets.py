"""Socket helpers over real loopback ZeroMQ sockets."""
import pytest
import zmq

from common.sockets import bound, connected, parse_address, recv_frames


@pytest.mark.parametrize("address,want", [("tcp://127.0.0.1:5555", ("127.0.0.1", 5555)),
                                          ("tcp://learner.internal:6000", ("learner.internal", 6000)),
                                          ("tcp://[::1]:7000", ("[::1]", 7000))])
def test_parse_address(address, want):
    assert parse_address(address) == want


@pytest.mark.parametrize("address", ["127.0.0.1:5555", "tcp://host", "tcp://host:0", "tcp://host:70000", "udp://h:1"])
def test_parse_address_says_what_form_is_expected(address):
    with pytest.raises(ValueError, match="tcp://HOST:PORT"):
        parse_address(address)


@pytest.fixture
def ctx():
    c = zmq.Context()
    yield c
    c.destroy(linger=0)


def bound_anywhere(ctx, kind, **kw):
    """A socket bound by common.sockets.bound to a port the system picks (port 0), and its address."""
    s = bound(ctx, kind, "127.0.0.1", 0, **kw)
    return s, s.getsockopt(zmq.LAST_ENDPOINT).decode()


def test_receive_times_out_instead_of_hanging(ctx):
    pull, _ = bound_anywhere(ctx, zmq.PULL, max_bytes=1 << 20)
    assert recv_frames(pull, timeout_ms=200) is None  # it returned, with nothing: it did not hang


def test_bound_socket_drops_a_peer_that_sends_an_oversized_message(ctx):
    pull, addr = bound_anywhere(ctx, zmq.PULL, max_bytes=1000)
    big = connected(ctx, zmq.PUSH, addr)
    big.send_multipart([b"x" * 5000])
    assert recv_frames(pull, timeout_ms=500) is None  # never delivered: ZeroMQ cut that peer off
    small = connected(ctx, zmq.PUSH, addr)
    small.send_multipart([b"hello"])
    assert recv_frames(pull, timeout_ms=2000) == [b"hello"]  # and the socket still serves others


def test_the_base_port_fixture_holds_its_ports_for_a_learner_only(ctx, base_port):
    """The learner binds P..P+3 itself, so the tests' fixture probes them and holds them for the
    test: a plain bind (another probe, another program) fails on each, while a ZeroMQ listener
    (SO_REUSEADDR) still binds there, and a client reaches it."""
    import socket

    for i in range(5):
        with socket.socket() as other, pytest.raises(OSError):
            other.bind(("127.0.0.1", base_port + i))
    pull = bound(ctx, zmq.PULL, "127.0.0.1", base_port + 1, max_bytes=1000)
    push = connected(ctx, zmq.PUSH, f"tcp://127.0.0.1:{base_port + 1}")
    push.send_multipart([b"here"])
    assert recv_frames(pull, timeout_ms=2000) == [b"here"]
