"""Atomic writes and the stop flag."""
import os
import signal

import pytest

from common.files import atomic_write, write_json
from common.stopping import StopFlag, stop_on_signals


def test_a_write_replaces_the_file_whole_or_leaves_the_old_one(tmp_path):
    path = str(tmp_path / "f.json")
    write_json(path, {"a": 1})
    assert open(path).read() == '{"a": 1}'

    def broken(fh):
        fh.write(b"half")
        raise OSError("disk full")

    with pytest.raises(OSError):
        atomic_write(path, broken, durable=True)
    assert open(path).read() == '{"a": 1}' and os.listdir(tmp_path) == ["f.json"]  # no temporary left
    atomic_write(path, b"bytes", durable=True)
    assert open(path, "rb").read() == b"bytes"


def test_the_stop_flag_is_set_by_a_signal_and_runs_its_callback():
    seen = []
    old = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    try:
        flag = stop_on_signals(lambda: seen.append(1))
        assert not flag and not flag()
        os.kill(os.getpid(), signal.SIGTERM)
        assert flag and flag() and flag.signum == signal.SIGTERM and seen == [1]
    finally:
        signal.signal(signal.SIGTERM, old[0])
        signal.signal(signal.SIGINT, old[1])
    f = StopFlag()
    f.set()
    assert f.is_set
