import os
import socket
import subprocess
import sys

import pytest


def _free(port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
            return True
        except OSError:
            return False


@pytest.fixture
def base_port():
    """A port p with p .. p+3 free on loopback (control, experience, weights, policy service)."""
    import random

    for _ in range(200):
        p = random.randrange(20000, 60000)
        if all(_free(p + i) for i in range(4)):
            return p
    pytest.fail("no four consecutive free ports")


@pytest.fixture
def doomfleet_cmd():
    return [sys.executable, "-m", "doomfleet.cli"]


def run_cmd(cmd, timeout, **kw):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env, **kw)


def wait_until(cond, timeout, what, every=0.3):
    """Poll cond() until it holds, or fail the test naming what never happened."""
    import time

    end = time.time() + timeout
    while time.time() < end:
        if cond():
            return
        time.sleep(every)
    pytest.fail(f"timed out waiting for {what}")
