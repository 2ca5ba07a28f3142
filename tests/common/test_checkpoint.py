"""Checkpoints: atomic, checksummed, and loaded without running code."""
from __future__ import annotations

import hashlib
import json
import os
import shlex

import pytest
import torch

from common import checkpoint
from common.checkpoint import CheckpointError, load_file, load_latest, save


def _state(step=5):
    g = torch.Generator().manual_seed(step)
    return {
        "model": {"w": torch.randn(3, 4, generator=g), "b": torch.zeros(4)},
        "optimizer": {"step": torch.tensor(float(step)), "sq": [torch.ones(2), torch.ones(3) * 2]},
        "counters": {"observations": 1000 * step, "updates": 10 * step, "epsilon": 0.5, "run_id": "r1"},
        "rng": torch.get_rng_state(),
    }


def _sha(path):
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


def _write_manifest(folder, name, digest):
    (folder / checkpoint.MANIFEST).write_text(json.dumps({"file": name, "sha256": digest, "format": 1}))


def test_save_and_load_latest_round_trip(tmp_path):
    state = _state()
    path = save(str(tmp_path), "ckpt_000000000005.pt", state)
    assert os.path.basename(path) == "ckpt_000000000005.pt"
    got = load_latest(str(tmp_path))
    assert got["format"] == checkpoint.CHECKPOINT_FORMAT
    assert got["counters"] == state["counters"]
    for k in ("w", "b"):
        assert torch.equal(got["model"][k], state["model"][k])
    assert torch.equal(got["optimizer"]["step"], state["optimizer"]["step"])
    assert all(torch.equal(a, b) for a, b in zip(got["optimizer"]["sq"], state["optimizer"]["sq"]))
    assert torch.equal(got["rng"], state["rng"])


def test_save_does_not_modify_callers_state(tmp_path):
    state = _state()
    save(str(tmp_path), "ckpt_1.pt", state)
    assert "format" not in state


def test_latest_is_the_last_saved(tmp_path):
    save(str(tmp_path), "ckpt_000000000001.pt", _state(1))
    save(str(tmp_path), "ckpt_000000000002.pt", _state(2))
    assert load_latest(str(tmp_path))["counters"]["observations"] == 2000


def test_save_creates_the_folder_and_leaves_no_temporary_files(tmp_path):
    folder = tmp_path / "a" / "b"
    save(str(folder), "ckpt_1.pt", _state())
    assert sorted(os.listdir(folder)) == ["ckpt_1.pt", "ckpt_1.pt.sha256", "latest.json"]  # (its checksum beside it)


def test_manifest_records_file_and_checksum(tmp_path):
    path = save(str(tmp_path), "ckpt_1.pt", _state())
    manifest = json.loads((tmp_path / "latest.json").read_text())
    assert manifest["file"] == "ckpt_1.pt"
    assert manifest["sha256"] == _sha(path)


# --------------------------------------------------------------------------------------------
# corrupt or missing
# --------------------------------------------------------------------------------------------

def test_truncated_checkpoint_is_refused_by_checksum(tmp_path):
    path = save(str(tmp_path), "ckpt_1.pt", _state())
    data = open(path, "rb").read()
    with open(path, "wb") as fh:
        fh.write(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="checksum"):
        load_latest(str(tmp_path))


def test_flipped_byte_is_refused_by_checksum(tmp_path):
    path = save(str(tmp_path), "ckpt_1.pt", _state())
    data = bytearray(open(path, "rb").read())
    data[len(data) // 2] ^= 0x01
    with open(path, "wb") as fh:
        fh.write(bytes(data))
    with pytest.raises(CheckpointError, match="checksum"):
        load_latest(str(tmp_path))


@pytest.mark.parametrize("manifest", [
    "{not json",
    "",
    "[1, 2]",
    '"ckpt_1.pt"',
    '{"file": "ckpt_1.pt"}',
    '{"sha256": "00"}',
    '{"file": 3, "sha256": "00"}',
    '{"file": "ckpt_1.pt", "sha256": null}',
    '{"file": "../ckpt_1.pt", "sha256": "00"}',
    '{"file": "/etc/passwd", "sha256": "00"}',
    '{"file": ".tmp-ckpt_1.pt", "sha256": "00"}',
])
def test_corrupt_manifest_is_refused(tmp_path, manifest):
    save(str(tmp_path), "ckpt_1.pt", _state())
    (tmp_path / "latest.json").write_text(manifest)
    with pytest.raises(CheckpointError):
        load_latest(str(tmp_path))


def test_manifest_in_invalid_utf8_is_refused(tmp_path):
    save(str(tmp_path), "ckpt_1.pt", _state())
    (tmp_path / "latest.json").write_bytes(b"\xff\xfe{\x00")
    with pytest.raises(CheckpointError):
        load_latest(str(tmp_path))


def test_manifest_with_wrong_checksum_is_refused(tmp_path):
    save(str(tmp_path), "ckpt_1.pt", _state())
    _write_manifest(tmp_path, "ckpt_1.pt", "0" * 64)
    with pytest.raises(CheckpointError, match="checksum"):
        load_latest(str(tmp_path))


def test_missing_folder_is_refused(tmp_path):
    with pytest.raises(CheckpointError, match="no checkpoint"):
        load_latest(str(tmp_path / "nowhere"))


def test_folder_without_manifest_is_refused(tmp_path):
    torch.save({"format": 1}, tmp_path / "ckpt_1.pt")
    with pytest.raises(CheckpointError, match="no checkpoint"):
        load_latest(str(tmp_path))


def test_manifest_naming_a_missing_file_is_refused(tmp_path):
    path = save(str(tmp_path), "ckpt_1.pt", _state())
    os.unlink(path)
    with pytest.raises(CheckpointError, match="no checkpoint file"):
        load_latest(str(tmp_path))


def test_file_of_another_format_is_refused(tmp_path):
    path = tmp_path / "ckpt_1.pt"
    torch.save({"format": 99, "model": {}}, path)
    _write_manifest(tmp_path, "ckpt_1.pt", _sha(path))
    with pytest.raises(CheckpointError, match="format"):
        load_latest(str(tmp_path))


def test_file_that_is_not_a_dict_is_refused(tmp_path):
    path = tmp_path / "ckpt_1.pt"
    torch.save([torch.zeros(2)], path)
    with pytest.raises(CheckpointError, match="format"):
        load_file(str(path))


def test_file_that_is_not_a_torch_file_is_refused(tmp_path):
    path = tmp_path / "ckpt_1.pt"
    path.write_bytes(b"definitely not a checkpoint")
    _write_manifest(tmp_path, "ckpt_1.pt", _sha(path))
    with pytest.raises(CheckpointError, match="not a readable"):
        load_latest(str(tmp_path))


class _Payload:
    """Pickles to a call of os.system that creates a marker file (harmless)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {shlex.quote(self.marker)}",))


def test_payload_really_runs_code_when_unpickled_unsafely(tmp_path):
    # Control: the payload used below does execute under a full unpickler.
    marker = tmp_path / "control-marker"
    path = tmp_path / "evil.pt"
    torch.save({"format": 1, "x": _Payload(marker)}, path)
    torch.load(path, weights_only=False)
    assert marker.exists()


def test_pickled_code_is_never_executed_even_with_a_valid_checksum(tmp_path):
    marker = tmp_path / "pwned"
    path = tmp_path / "ckpt_000000000001.pt"
    torch.save({"format": 1, "model": _Payload(marker)}, path)
    _write_manifest(tmp_path, path.name, _sha(path))
    with pytest.raises(CheckpointError, match="not a readable"):
        load_latest(str(tmp_path))
    assert not marker.exists()


# --------------------------------------------------------------------------------------------
# pruning
# --------------------------------------------------------------------------------------------

def _ckpts(folder):
    """The checkpoint files; each one's checksum file goes with it."""
    files = set(os.listdir(folder))
    out = sorted(f for f in files if f.startswith("ckpt_") and f.endswith(".pt"))
    assert {f for f in files if f.endswith(".sha256")} == {f + ".sha256" for f in out}, files
    return out


def test_keep_prunes_the_oldest_periodic_files(tmp_path):
    (tmp_path / "final.pt").write_bytes(b"x")
    (tmp_path / "notes.txt").write_text("keep me")
    names = [f"ckpt_{i:012d}.pt" for i in range(1, 6)]
    for i, name in enumerate(names, 1):
        save(str(tmp_path), name, _state(i), keep=2)
    left = _ckpts(tmp_path)
    assert names[0] not in left and names[1] not in left   # oldest go first
    assert left[-2:] == names[-2:]                          # newest stay
    assert (tmp_path / "final.pt").exists() and (tmp_path / "notes.txt").exists()
    assert load_latest(str(tmp_path))["counters"]["observations"] == 5000


def test_keep_n_leaves_exactly_n_periodic_files(tmp_path):
    names = [f"ckpt_{i:012d}.pt" for i in range(1, 6)]
    for i, name in enumerate(names, 1):
        save(str(tmp_path), name, _state(i), keep=2)
    assert _ckpts(tmp_path) == names[-2:]


def test_keep_zero_keeps_everything(tmp_path):
    names = [f"ckpt_{i:012d}.pt" for i in range(1, 5)]
    for i, name in enumerate(names, 1):
        save(str(tmp_path), name, _state(i), keep=0)
    assert _ckpts(tmp_path) == names


def test_pruning_never_deletes_the_file_just_saved(tmp_path):
    for i in range(1, 4):
        path = save(str(tmp_path), f"ckpt_{i:012d}.pt", _state(i), keep=1)
        assert os.path.exists(path)
        assert load_latest(str(tmp_path))["counters"]["updates"] == 10 * i


def test_network_weights_names_what_a_checkpoint_lacks():
    from common.checkpoint import network_weights

    net = {"arch": "mnih2013", "head": "lstm_actor_critic"}
    assert network_weights({"algo_name": "a3c", "net": net, "policy_key": "model", "algo": {"model": {"w": 1}}}) == \
        ("a3c", net, {"w": 1})
    for bad in ({}, {"algo_name": "dqn", "net": net, "policy_key": "online", "algo": {}},
                {"algo_name": "ppo", "net": net, "algo": {"online": {}}},
                {"algo_name": "dqn", "net": net, "policy_key": "online", "algo": "not a map"},
                {"algo_name": "dqn", "policy_key": "online", "algo": {"online": {}}}):
        with pytest.raises(CheckpointError, match="no policy network"):
            network_weights(bad)


def test_array_files_are_checked_and_never_unpickled(tmp_path):
    import numpy as np

    from common.checkpoint import load_arrays, save_arrays

    digest = save_arrays(str(tmp_path), "r.npz", {"a": np.arange(5), "b": np.zeros((2, 3), np.uint8)})
    back = load_arrays(str(tmp_path / "r.npz"), digest)
    assert back["a"].tolist() == [0, 1, 2, 3, 4] and back["b"].shape == (2, 3)
    with pytest.raises(CheckpointError, match="checksum"):
        load_arrays(str(tmp_path / "r.npz"), "0" * 64)
    np.savez(tmp_path / "evil.npz", x=np.array([{"code": 1}], dtype=object))  # needs pickle to load
    with pytest.raises(CheckpointError, match="not a readable array file"):
        load_arrays(str(tmp_path / "evil.npz"), __import__("hashlib").sha256((tmp_path / "evil.npz").read_bytes()).hexdigest())


def test_large_arrays_come_back_as_read_only_maps_of_the_file(tmp_path):
    """A replay snapshot's frames are mapped, not read: restoring copies them into the memory
    once, from the file, instead of holding a second copy (issue 26). The rest are copies."""
    import numpy as np

    from common.checkpoint import load_arrays, save_arrays
    from common.replay_format import Blocks

    frames = np.random.default_rng(0).integers(0, 256, (300, 60, 80), dtype=np.uint8)
    arrays = {"frames": frames, "counters": np.arange(7), "frame_blocks": Blocks([b"abc", b"", b"defg"]),
              "empty": np.zeros((0, 3), np.uint8)}
    digest = save_arrays(str(tmp_path), "r.npz", arrays)
    back = load_arrays(str(tmp_path / "r.npz"), digest, mapped=("frames", "frame_blocks", "empty", "absent"))
    assert isinstance(back["frames"], np.memmap) and not back["frames"].flags.writeable
    np.testing.assert_array_equal(back["frames"], frames)
    assert bytes(back["frame_blocks"]) == b"abcdefg" and back["empty"].shape == (0, 3)
    assert not isinstance(back["counters"], np.memmap) and back["counters"].tolist() == list(range(7))
    assert "absent" not in back


def test_a_damaged_latest_is_passed_over_for_the_newest_whole_one(tmp_path):
    """load_newest_good: latest.json's file, verified; where it is damaged (or latest.json is),
    the newest other file that matches the checksum kept beside it; a damaged older one is
    passed over too, and none whole is an error naming what was tried."""
    import os
    import time

    from common.checkpoint import CheckpointError, load_newest_good, save

    folder = str(tmp_path)
    for k in (1, 2, 3):
        save(folder, f"ckpt_{k}.pt", {"counters": {"observations": k}})
        os.utime(os.path.join(folder, f"ckpt_{k}.pt"), (time.time() + k, time.time() + k))  # written in that order
    state, name, passed = load_newest_good(folder)
    assert (state["counters"]["observations"], name, passed) == (3, "ckpt_3.pt", [])

    def damage(name):  # (its time of writing kept: the order is the learner's)
        path = os.path.join(folder, name)
        times = (os.path.getatime(path), os.path.getmtime(path))
        with open(path, "r+b") as fh:
            fh.seek(40)
            fh.write(b"\xff" * 16)
        os.utime(path, times)

    damage("ckpt_3.pt")
    state, name, passed = load_newest_good(folder)
    assert (state["counters"]["observations"], name) == (2, "ckpt_2.pt")
    assert [f for f, _ in passed] == ["ckpt_3.pt"] and "checksum" in passed[0][1]
    damage("ckpt_2.pt")
    state, name, passed = load_newest_good(folder)
    assert (name, [f for f, _ in passed]) == ("ckpt_1.pt", ["ckpt_3.pt", "ckpt_2.pt"])
    with open(os.path.join(folder, "latest.json"), "w") as fh:
        fh.write("{not json")
    assert load_newest_good(folder)[1] == "ckpt_1.pt"  # a torn latest.json: ckpt_3 is no longer named, still damaged
    damage("ckpt_1.pt")
    with pytest.raises(CheckpointError, match="no checkpoint .* loads"):
        load_newest_good(folder)
