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
    """Appends one JSON object per line to metrics.jsonl; flushed after every row."""

    def __init__(self, path: str):
        name = os.path.join(path, "metrics.jsonl")
        self._fh = open(name, "a")
        self._fh.write(line_start(name))  # a row torn by a killed learner stays on its own line

    def write(self, row: dict) -> None:
        self._fh.write(json.dumps(row) + "\n")
        self._fh.flush()

    def close(self) -> None:
        self._fh.close()
