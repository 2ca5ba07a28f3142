"""Run directories: runs/{scenario}__{algo}__{seed}__{time}/ with the resolved config,
metrics as JSON lines, and checkpoints."""
from __future__ import annotations

import json
import os
import time

from common.config import Config, ConfigError, load_json
from common.files import write_json


def scenario_name(scenario: str) -> str:
    return os.path.splitext(os.path.basename(scenario))[0]


def create(cfg: Config) -> str:
    name = f"{scenario_name(cfg.env.scenario)}__{cfg.run.algo}__{cfg.run.seed}__{int(time.time())}"
    path = os.path.join(cfg.run.run_root, name)
    suffix = 1
    while os.path.exists(path):
        path = os.path.join(cfg.run.run_root, f"{name}_{suffix}")
        suffix += 1
    os.makedirs(os.path.join(path, "checkpoints"))
    save_config(path, cfg)
    return path


def create_at(path: str, cfg: Config) -> str:
    """A run started in `path` (an empty or missing folder, or one whose run never reached
    its first checkpoint)."""
    os.makedirs(os.path.join(path, "checkpoints"), exist_ok=True)
    save_config(path, cfg)
    return path


def has_checkpoint(path: str) -> bool:
    """Whether `path` holds a run with a checkpoint to resume."""
    return os.path.isfile(os.path.join(path, "config.json")) and \
        os.path.isfile(os.path.join(path, "checkpoints", "latest.json"))


def save_config(path: str, cfg: Config) -> None:
    write_json(os.path.join(path, "config.json"), cfg.to_dict(), durable=True, indent=2)


def load_config(path: str) -> Config:
    cfg_path = os.path.join(path, "config.json")
    if not os.path.isfile(cfg_path):
        raise ConfigError(f"{path} is not a doomfleet run directory (no config.json)")
    return Config.from_dict(load_json(cfg_path))


def line_start(path: str) -> str:
    """"\n" when the file ends in a torn line (a write cut short), so the next row starts clean."""
    try:
        with open(path, "rb") as fh:
            fh.seek(-1, os.SEEK_END)
            return "" if fh.read(1) == b"\n" else "\n"
    except OSError:  # missing or empty
        return ""


class MetricsWriter:
    """Appends one JSON object per line to metrics.jsonl, each row in one write. A row the disk
    refuses (full) is cut off again, so the file keeps whole lines, and the OSError raised."""

    def __init__(self, path: str):
        name = os.path.join(path, "metrics.jsonl")
        self._fd = os.open(name, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            self._append(line_start(name).encode())  # a row torn by a killed learner stays on its own line
        except OSError:
            pass  # (a full disk: the next row tries again)

    def write(self, row: dict) -> None:
        self._append((json.dumps(row) + "\n").encode())

    def _append(self, data: bytes) -> None:
        size = os.fstat(self._fd).st_size
        view = memoryview(data)
        try:
            while view:
                view = view[os.write(self._fd, view):]
        except OSError:
            try:
                os.ftruncate(self._fd, size)  # no torn row left behind
            except OSError:
                pass
            raise

    def close(self) -> None:
        os.close(self._fd)
