"""What of a run survives its learner: the counters, the checkpoints (with the replay snapshot
beside them, for trainers that have one) and the last weights version broadcast.

Checkpoints are unique and sorted oldest first (`ckpt_<observations>_<updates>_<ms>.pt`), so a
new one never overwrites the one in use; epoch checkpoints (`epoch_0001.pt`) are kept for good.
Periodic ones are written by a background thread from a copy of the state, so the learner's
loop goes on serving actors while a large replay snapshot goes to disk.
"""
from __future__ import annotations

import copy
import logging
import os
import time

from dataclasses import asdict, dataclass, fields

from common import checkpoint
from common.files import atomic_write
from common.replay_format import ReplayCounters
from learner.algos.base import Progress
from learner.run.background import BackgroundWriter

log = logging.getLogger("learner")

PUBLISHED_VERSION = "weights_version"  # file in the run directory: the last version broadcast
STARTS = "learner_starts"  # file in the run directory: how many times a learner started there


@dataclass
class RunCounters:
    """The run's counters, saved in every checkpoint (`counters`, by name) and resumed."""

    frames: int = 0  # game frames the actors' steps played (epsilon anneals over these)
    observations: int = 0  # agent steps received (budgets and epochs count these)
    episodes: int = 0  # episodes finished
    version: int = 0  # the last weights version published
    elapsed_s: float = 0.0  # seconds trained, across restarts
    wire_bytes: int = 0  # experience bytes read
    epoch: int = 0  # epochs ended

    def as_dict(self) -> dict:
        return asdict(self)

    def add(self, counts: dict) -> None:
        """Add counts by name (a learner group's sums of what its ranks read in a turn)."""
        for k, v in counts.items():
            setattr(self, k, getattr(self, k) + v)

    def restore(self, saved: dict) -> None:
        """The counters a checkpoint saved; one added since it was written keeps its default."""
        for f in fields(self):
            if f.name in saved:
                setattr(self, f.name, type(f.default)(saved[f.name]))


class RunState:
    def __init__(self, run_dir: str, keep_checkpoints: int = 3, run_id: str | None = None):
        """run_id: the run's name where run_dir is not named after it (a group's rank r > 0
        keeps its records in RUN/rank{r}: learner/lockstep.py)."""
        self.run_dir = run_dir
        self.run_id = run_id or os.path.basename(run_dir.rstrip("/"))
        self.ckpt_dir = os.path.join(run_dir, "checkpoints")
        self.keep = keep_checkpoints
        self.c = RunCounters()
        self.writer = BackgroundWriter()
        self._since = time.monotonic()  # wall time since then is not yet in c.elapsed_s

    # -- counters ---------------------------------------------------------------------------
    def progress(self) -> Progress:
        return Progress(self.c.observations, self.c.frames, self.c.version)

    def elapsed_s(self) -> float:
        return self.c.elapsed_s + time.monotonic() - self._since

    def bank_time(self) -> None:
        """Fold the wall time since the last call into the counters (before a checkpoint)."""
        now = time.monotonic()
        self.c.elapsed_s += now - self._since
        self._since = now

    def restore(self, counters: dict) -> None:
        """Counters of a checkpoint; one added since it was written starts at its default.
        Versions published after it was written go on counting up."""
        self.c.restore(counters)
        self.c.version = max(self.c.version, self.read_published_version())
        self._since = time.monotonic()

    # -- weights versions -------------------------------------------------------------------
    def next_version(self, updates: int) -> int:
        """The version of a new broadcast: above every earlier one, and at least the updates."""
        self.c.version = max(self.c.version + 1, updates)
        self._note_published_version()
        return self.c.version

    def read_published_version(self) -> int:
        try:
            with open(os.path.join(self.run_dir, PUBLISHED_VERSION)) as fh:
                return max(0, int(fh.read().strip() or 0))
        except (OSError, ValueError):
            return 0

    def _note_published_version(self) -> None:
        """A hint for a restarted learner (not fsynced: losing it only means actors see a lower
        version once, which they handle)."""
        try:
            atomic_write(os.path.join(self.run_dir, PUBLISHED_VERSION), str(self.c.version))
        except OSError as e:
            log.debug("cannot note the published version: %s", e)

    def count_start(self) -> int:
        """This learner's start in its run directory: 1, 2, ... (written before any actor is
        welcomed, so that a learner started again after a crash never counts the same start).
        A file that is there but unreadable counts on from the clock's milliseconds instead of
        from 0, so that no start before it, and none of its actors' seeds, comes again."""
        path = os.path.join(self.run_dir, STARTS)
        try:
            with open(path) as fh:
                text = fh.read(64).strip()
            before = int(text)
            if not 0 <= before < 2**62:
                raise ValueError(f"{before} is not a count")
        except FileNotFoundError:
            before = 0
        except (OSError, ValueError, UnicodeDecodeError) as e:
            before = time.time_ns() // 10**6
            log.warning("%s is unreadable (%s): counting this learner's start from %d instead, so that "
                        "no earlier start's actor seeds repeat", path, e, before + 1)
        atomic_write(path, str(before + 1), durable=True)  # a power cut must not bring a start back
        return before + 1

    # -- checkpoints ------------------------------------------------------------------------
    def periodic_name(self, updates: int) -> str:
        return f"ckpt_{self.c.observations:012d}_{updates:010d}_{time.time_ns() // 10**6}.pt"

    def save(self, name: str, state: dict, arrays: dict | None = None, final: bool = False,
             background: bool = False) -> str:
        """Write a checkpoint, and the replay arrays beside it if given. In the background, the
        loop only copies them (a fraction of a second for a full replay) and a thread writes
        them; any earlier write is finished first, so files never interleave."""
        path = os.path.join(self.ckpt_dir, name)
        try:
            self.writer.wait()
            if not background:
                self._write(name, state, arrays, final)
                return path
            state = copy.deepcopy(state)  # tensors cloned: training goes on while it is written
            arrays = None if arrays is None else {k: v.copy() for k, v in arrays.items()}
            self.writer.submit(f"checkpoint {name}", lambda: self._write(name, state, arrays, final))
        except BaseException:
            _end_streams(arrays)
            raise
        return path

    def _write(self, name: str, state: dict, arrays: dict | None, final: bool) -> None:
        try:
            self._write_files(name, state, arrays, final)
        finally:
            _end_streams(arrays)

    def _write_files(self, name: str, state: dict, arrays: dict | None, final: bool) -> None:
        os.makedirs(self.ckpt_dir, exist_ok=True)
        snapshot = None
        if arrays is not None:
            snapshot = f"replay_{name[:-3]}.npz"  # written first: a checkpoint never names a missing file
            state["replay_snapshot"] = {"file": snapshot, "sha256": checkpoint.save_arrays(self.ckpt_dir, snapshot, arrays)}
        path = checkpoint.save(self.ckpt_dir, name, state, keep=self.keep)
        if snapshot is not None:  # only the latest checkpoint's replay is kept (it is large)
            for f in os.listdir(self.ckpt_dir):
                if f.startswith("replay_") and f.endswith(".npz") and f != snapshot:
                    os.unlink(os.path.join(self.ckpt_dir, f))
        log.info("%scheckpoint %s%s", "final " if final else "", path,
                 f" with the replay memory ({ReplayCounters.of(arrays).size} transitions)" if snapshot else "")

    def load_latest(self) -> dict:
        """The latest checkpoint; where it is damaged or missing, the newest earlier one that is
        whole (said: a resume from it loses what came after it)."""
        state, name, passed = checkpoint.load_newest_good(self.ckpt_dir)
        for f, why in passed:
            log.error("checkpoint %s cannot be used (%s): passed over", f, why)
        if passed:
            log.warning("resuming from %s, the newest checkpoint that is whole", name)
        return state

    def checkpoints_by_turn(self) -> dict:
        """{(observations, updates): file} of the periodic and final checkpoints on disk (their
        names say; of two at one turn, the newer)."""
        out = {}
        for name in sorted(os.listdir(self.ckpt_dir)) if os.path.isdir(self.ckpt_dir) else ():
            parts = name[:-3].split("_") if name.startswith("ckpt_") and name.endswith(".pt") else []
            if len(parts) == 4 and parts[1].isdigit() and parts[2].isdigit():
                out[(int(parts[1]), int(parts[2]))] = name
        return out

    def load_at(self, turn: tuple) -> dict:
        """The checkpoint taken at `turn`, (observations, updates) (the latest's checksum checked
        where it is that one)."""
        name = self.checkpoints_by_turn()[turn]
        latest = checkpoint.latest_file(self.ckpt_dir) if os.path.isfile(os.path.join(self.ckpt_dir, "latest.json")) else ""
        if os.path.basename(latest) == name:
            return checkpoint.load_latest(self.ckpt_dir)  # that turn's file, verified, or CheckpointError
        return checkpoint.load_file(os.path.join(self.ckpt_dir, name))

    def replay_snapshot(self, state: dict) -> dict:
        """The replay arrays a checkpoint names, verified (CheckpointError otherwise)."""
        return checkpoint.replay_snapshot(self.ckpt_dir, state)


def _end_streams(arrays: dict | None) -> None:
    """A streamed array (a raw frame ring's snapshot) not written to its end stops keeping the
    ring as it was: the memory stops copying blocks for it."""
    for v in (arrays or {}).values():
        if getattr(v, "streamed", False):
            v.close()
