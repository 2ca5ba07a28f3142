"""Atomic checkpoints that load without executing code.

A checkpoint is a torch file of tensors and plain values, read back with weights_only=True.
It is written to a temporary file, fsynced, renamed into place, and only then named in
`latest.json` together with its sha256; a file that does not match its checksum is refused, so
a checkpoint is either whole or ignored. Each file's sha256 is also kept beside it
(`NAME.pt.sha256`), so that where the latest is damaged or gone a learner resumes from the newest
earlier one that is whole (`load_newest_good`).
"""
from __future__ import annotations

import hashlib
import json
import os
import re
import zipfile

import numpy as np
import torch

from common.files import atomic_write

CHECKPOINT_FORMAT = 2  # 2: the policy network named by policy_key, networks described with a head
MANIFEST = "latest.json"
SIDECAR = ".sha256"  # NAME.pt.sha256: the file's checksum, for a resume that passes over a damaged latest


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be used; the message says which file and why."""


def _sha256(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def save(folder: str, name: str, state: dict, keep: int = 0) -> str:
    """Write state to folder/name atomically and make it the latest; keep the newest `keep`
    periodic files (0 keeps all)."""
    os.makedirs(folder, exist_ok=True)
    path = os.path.join(folder, name)
    state = dict(state, format=CHECKPOINT_FORMAT)
    atomic_write(path, lambda fh: torch.save(state, fh), durable=True)
    digest = _sha256(path)
    atomic_write(path + SIDECAR, digest, durable=True)
    manifest = {"file": name, "sha256": digest, "format": CHECKPOINT_FORMAT}
    atomic_write(os.path.join(folder, MANIFEST), json.dumps(manifest), durable=True)
    if keep:
        pattern = re.compile(r"^ckpt_[\d_]+\.pt$")
        periodic = sorted(f for f in os.listdir(folder) if pattern.match(f))  # zero-padded: oldest first
        for f in periodic[:-keep]:
            if f != name:
                os.unlink(os.path.join(folder, f))
                if os.path.exists(os.path.join(folder, f + SIDECAR)):
                    os.unlink(os.path.join(folder, f + SIDECAR))
    return path


def save_arrays(folder: str, name: str, arrays: dict) -> str:
    """numpy arrays to folder/name (.npz, uncompressed) atomically; returns the file's sha256,
    which the checkpoint that refers to it records. A value that is a list of bytes (a
    compressed replay's packed blocks, common/replay_format.Blocks) is saved as one uint8 array
    of their concatenation, written block by block: it is never joined in memory; so is one
    marked `streamed` (shape, dtype and blocks(): a raw frame ring, learner/algos/dqn/frame_snapshot.py)."""
    path = os.path.join(folder, name)
    atomic_write(path, lambda fh: _write_npz(fh, arrays), durable=True)
    return _sha256(path)


def _write_npz(fh, arrays: dict) -> None:
    """What np.savez writes (members NAME.npy, stored), streaming each member."""
    with zipfile.ZipFile(fh, "w", zipfile.ZIP_STORED, allowZip64=True) as z:
        for key, value in arrays.items():
            with z.open(key + ".npy", "w", force_zip64=True) as out:
                if getattr(value, "streamed", False):  # written block by block as its producer hands them over
                    header = {"descr": np.lib.format.dtype_to_descr(np.dtype(value.dtype)), "fortran_order": False,
                              "shape": tuple(value.shape)}
                    np.lib.format.write_array_header_2_0(out, header)
                    for block in value.blocks():
                        out.write(memoryview(np.ascontiguousarray(block)).cast("B"))
                elif isinstance(value, list):
                    header = {"descr": "|u1", "fortran_order": False, "shape": (sum(len(b) for b in value),)}
                    np.lib.format.write_array_header_2_0(out, header)
                    for block in value:
                        out.write(block)
                else:
                    np.lib.format.write_array(out, np.asanyarray(value), allow_pickle=False)


def load_arrays(path: str, sha256: str, mapped: tuple = ()) -> dict:
    """Arrays saved by save_arrays, verified against their checksum; never unpickles. Those
    named in `mapped` (the large ones: a replay's frames) are read-only memory maps of the file
    instead of copies, so a reader that copies them into place never holds them twice."""
    if not os.path.isfile(path):
        raise CheckpointError(f"no file at {path}")
    if _sha256(path) != sha256:
        raise CheckpointError(f"{path} does not match its recorded checksum (partial or corrupt write)")
    try:
        with np.load(path, allow_pickle=False) as z:
            names = [k for k in z.files if k not in mapped]
            out = {k: z[k] for k in names}
            for k in set(mapped) & set(z.files):
                out[k] = _mapped_member(path, z.zip.getinfo(k + ".npy"))
            return out
    except Exception as e:
        raise CheckpointError(f"{path} is not a readable array file ({type(e).__name__}: {str(e)[:200]})") from None


def _mapped_member(path: str, info: zipfile.ZipInfo) -> np.ndarray:
    """A stored (uncompressed) .npy member of a zip file as a read-only memory map."""
    if info.compress_type != zipfile.ZIP_STORED:
        raise ValueError(f"{info.filename} is compressed: it cannot be mapped")
    with open(path, "rb") as fh:
        fh.seek(info.header_offset)
        local = fh.read(30)  # the local header: its name and extra field lengths are its own
        if len(local) != 30 or local[:4] != b"PK\x03\x04":
            raise ValueError(f"{info.filename} has no local header")
        start = info.header_offset + 30 + int.from_bytes(local[26:28], "little") + int.from_bytes(local[28:30], "little")
        fh.seek(start)
        version = np.lib.format.read_magic(fh)
        if version not in ((1, 0), (2, 0)):
            raise ValueError(f"{info.filename} is .npy version {version}")
        read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
        shape, fortran, dtype = read_header(fh)
        offset = fh.tell()
    if dtype.hasobject or fortran:
        raise ValueError(f"{info.filename} holds objects or is in Fortran order")
    size = int(np.prod(shape)) * dtype.itemsize
    if offset - start + size != info.file_size:
        raise ValueError(f"{info.filename}'s header does not fit its size")
    if size == 0:
        return np.zeros(shape, dtype)
    return np.memmap(path, dtype, "r", offset, shape)


def network_weights(state: dict) -> tuple[str, dict, dict]:
    """(algorithm name, network description, state dict of the network actors act with) of a
    learner checkpoint. The checkpoint names which of its trainer's state dicts that is
    (`policy_key`), so no reader needs to know the algorithms."""
    algo, net, key = state.get("algo_name"), state.get("net"), state.get("policy_key")
    trainer = state.get("algo")
    if not isinstance(net, dict) or not isinstance(trainer, dict) or not isinstance(key, str) or key not in trainer:
        raise CheckpointError(f"the checkpoint holds no policy network (algo {algo!r}, policy_key {key!r})")
    return str(algo), net, trainer[key]


def load_file(path: str, sha256: str | None = None) -> dict:
    if not os.path.isfile(path):
        raise CheckpointError(f"no checkpoint file at {path}")
    if sha256 is not None and _sha256(path) != sha256:
        raise CheckpointError(f"{path} does not match its recorded checksum (partial or corrupt write)")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:
        raise CheckpointError(f"{path} is not a readable doomfleet checkpoint ({type(e).__name__}: {str(e)[:200]})") from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        got = state.get("format") if isinstance(state, dict) else type(state).__name__
        raise CheckpointError(f"{path} has checkpoint format {got!r}; this doomfleet reads format {CHECKPOINT_FORMAT}")
    return state


def latest_file(path: str) -> str:
    """The checkpoint file a run directory or its checkpoints folder names in latest.json (a
    file is returned as it is)."""
    if not os.path.isdir(path):
        return path
    folder = os.path.join(path, "checkpoints") if os.path.isdir(os.path.join(path, "checkpoints")) else path
    return os.path.join(folder, _manifest(folder)[0])


def _manifest(folder: str) -> tuple:
    mpath = os.path.join(folder, MANIFEST)
    try:
        with open(mpath) as fh:
            manifest = json.load(fh)
        name, digest = manifest["file"], manifest["sha256"]
        if not (isinstance(name, str) and isinstance(digest, str)) or os.sep in name or name.startswith("."):
            raise ValueError("bad manifest fields")
    except FileNotFoundError:
        raise CheckpointError(f"no checkpoint in {folder} (missing {MANIFEST})") from None
    except OSError as e:
        raise CheckpointError(f"cannot read {mpath}: {e.strerror}") from None
    except (ValueError, KeyError, TypeError) as e:
        raise CheckpointError(f"{mpath} is corrupt: {e}") from None
    return name, digest


def load_latest(folder: str) -> dict:
    """The checkpoint named by folder/latest.json, verified against its checksum."""
    name, digest = _manifest(folder)
    return load_file(os.path.join(folder, name), digest)


def load_newest_good(folder: str) -> tuple:
    """(state, its file name, [(file, why) passed over]): the checkpoint latest.json names,
    verified; where it is damaged, missing or unnamed, the newest other checkpoint file (by the
    time it was written) that loads and matches the checksum kept beside it. CheckpointError when
    none does (naming what was tried)."""
    passed, named = [], _manifest_name(folder)
    try:
        name, digest = _manifest(folder)
        return load_file(os.path.join(folder, name), digest), name, passed
    except CheckpointError as e:
        passed.append((named or MANIFEST, str(e)))
        first = e
    files = [f for f in (os.listdir(folder) if os.path.isdir(folder) else ())
             if f.endswith(".pt") and not f.startswith(".") and f != named]
    if not files:
        raise first  # nothing else to try: the latest's own reason
    for f in sorted(files, key=lambda f: os.path.getmtime(os.path.join(folder, f)), reverse=True):
        path = os.path.join(folder, f)
        try:
            with open(path + SIDECAR) as fh:
                digest = fh.read().strip()
        except OSError:
            digest = None  # written before checksums were kept beside the files: loaded unchecked
        try:
            return load_file(path, digest), f, passed
        except CheckpointError as e:
            passed.append((f, str(e)))
    raise CheckpointError(f"no checkpoint in {folder} loads: " + "; ".join(f"{f}: {why}" for f, why in passed)[:2000])


def _manifest_name(folder: str) -> str | None:
    """The file latest.json names, if it can be read at all (its file may be the damaged one)."""
    try:
        with open(os.path.join(folder, MANIFEST)) as fh:
            name = json.load(fh).get("file")
        return name if isinstance(name, str) else None
    except (OSError, ValueError, AttributeError):
        return None


def replay_snapshot(folder: str, state: dict | None = None) -> dict:
    """The replay snapshot that a checkpoint (default: the latest in folder) names, verified."""
    state = load_latest(folder) if state is None else state
    ref = state.get("replay_snapshot")
    if not isinstance(ref, dict) or not isinstance(ref.get("file"), str) or "/" in ref["file"]:
        raise CheckpointError(f"the checkpoint in {folder} has no replay snapshot (train with --dqn.replay_snapshot true)")
    return load_arrays(os.path.join(folder, ref["file"]), str(ref.get("sha256")), mapped=("frames", "frame_blocks"))
