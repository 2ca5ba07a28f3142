"""Writing files so that a reader, or a crash, never sees half of one.

Every file the project writes for another process or a later run (checkpoints, the run's
config, epoch rows' halves, evaluation results, actors.json, the published weights version) is
written to a temporary file in the same folder and renamed over the old one. With
`durable=True` the data and the rename are also fsynced: the file survives a power cut, at the
cost of a disk flush (checkpoints); hint files that are rewritten every few seconds skip it.
"""
from __future__ import annotations

import json
import os
import tempfile
from typing import Callable, Union

Content = Union[bytes, str, Callable]  # a callable is given the open binary file to write into


def atomic_write(path: str, content: Content, durable: bool = False) -> None:
    """Replace `path` with `content` in one step; raises OSError (the old file is untouched)."""
    folder = os.path.dirname(path) or "."
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp-", suffix=os.path.basename(path))
    try:
        with os.fdopen(fd, "wb") as fh:
            if callable(content):
                content(fh)
            else:
                fh.write(content.encode() if isinstance(content, str) else content)
            if durable:
                fh.flush()
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    if durable:
        dfd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)


def write_json(path: str, obj, durable: bool = False, indent: int | None = None) -> None:
    atomic_write(path, json.dumps(obj, indent=indent), durable)
