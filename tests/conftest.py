import contextlib
import os
import socket
import subprocess
import sys

import pytest

PORTS = 7  # P (control), P+1 (experience), P+2 (weights), P+3 (policy service), P+4 (a metrics port), P+5 and P+6 (actors' health ports)


def _port_range() -> tuple:
    """Where to look for free ports: below the kernel's ephemeral range, where the source ports of
    outgoing connections (many, from the tests' own clients) are not taken."""
    try:
        low = int(open("/proc/sys/net/ipv4/ip_local_port_range").read().split()[0])
    except (OSError, ValueError, IndexError):
        low = 32768
    return 10000, max(10000 + 1000, low) - PORTS


def _reserve(port: int):
    """Hold `port` on every address, or None if anything at all has it. The probe binds without
    SO_REUSEADDR, so it fails against any socket bound there (a listener, another test's
    reservation, TIME_WAIT); afterwards SO_REUSEADDR lets a learner's listening socket bind beside
    the held, never-listening one, while other probes still fail against it."""
    s = socket.socket()
    try:
        s.bind(("0.0.0.0", port))
    except OSError:
        s.close()
        return None
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    return s


@contextlib.contextmanager
def hold_ports():
    """A port P with P .. P+6 free for a learner (control, experience, weights, policy service, a
    metrics port) and two actors' health ports, held while the block runs. The learner takes one
    --service.port and binds P..P+3 itself (no port 0), so these are probed; to keep the probe
    from racing, each port stays bound (not listening) until the block ends: any other probe,
    ours in another pytest or a plain bind, fails against it, and only a socket with SO_REUSEADDR
    (ZeroMQ's and http.server's listeners) shares it. Sockets a test binds itself should take
    bind_to_random_port instead."""
    import random

    lo, hi = _port_range()
    for _ in range(200):
        p = random.randrange(lo, hi)
        held = []
        for i in range(PORTS):
            s = _reserve(p + i)
            if s is None:
                break
            held.append(s)
        if len(held) == PORTS:
            try:
                yield p
            finally:
                for s in held:
                    s.close()
            return
        for s in held:
            s.close()
    pytest.fail(f"no {PORTS} consecutive free ports in {lo}..{hi}")


@pytest.fixture
def base_port():
    """hold_ports() for the whole test."""
    with hold_ports() as p:
        yield p


@pytest.fixture
def doomfleet_cmd():
    return [sys.executable, "-m", "doomfleet.cli"]


def run_cmd(cmd, timeout, **kw):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env, **kw)


def text_of(path) -> str:
    """A file's text, or "" while it does not exist yet (a log a process has not begun)."""
    try:
        with open(path) as fh:
            return fh.read()
    except OSError:
        return ""


def wait_until(cond, timeout, what, every=0.3):
    """Poll cond() until it holds and return what it returned, or fail the test naming what never
    happened. The one way the tests wait for something; a fixed sleep is only for letting a
    timeout under test elapse. `what` may be a function, called at the failure, to say what was
    seen instead."""
    import time

    end = time.monotonic() + timeout
    while True:
        got = cond()
        if got:
            return got
        if time.monotonic() >= end:
            pytest.fail(f"timed out after {timeout} s waiting for {what() if callable(what) else what}")
        time.sleep(every)


# The suite runs on 2 processes (pytest-xdist, `-n auto` in pyproject.toml). The longest tests go
# first, so that the short ones fill the time beside them rather than leave one process alone at
# the end: the learning tests, then the other end-to-end (slow) runs, then the rest, each in the
# order it was collected. The order changes nothing a test checks.
LONGEST_FIRST = ("tests/test_learns.py", "tests/test_learner_group.py", "tests/test_churn.py",
                 "tests/deploy/test_image.py")


def pytest_collection_modifyitems(config, items):
    def rank(item) -> int:
        path = item.nodeid.split("::")[0]
        if path in LONGEST_FIRST:
            return LONGEST_FIRST.index(path)
        return len(LONGEST_FIRST) + (0 if item.get_closest_marker("slow") else 1)

    items.sort(key=rank)  # (stable: each rank keeps the collection's order)
