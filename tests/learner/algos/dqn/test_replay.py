"""Replay memory and episode assembly: each frame stored once, stacks built at sample time.
Every test runs on the plain memory and on the compressed one (in blocks of 3 frames, so
these small tests cross blocks, the block being filled and the ring's wrap)."""
import functools

import numpy as np
import pytest

from common.checkpoint import load_arrays, save_arrays
from feeding import Fed
from learner.algos.dqn.assembler import Assembler
from learner.algos.dqn.compressed_replay import CompressedReplayMemory
from learner.algos.dqn.replay import ReplayMemory

MEMORIES = {"plain": ReplayMemory, "zlib": functools.partial(CompressedReplayMemory, codec="zlib", block=3)}
Memory = ReplayMemory


@pytest.fixture(autouse=True, params=sorted(MEMORIES))
def memory(request):
    global Memory
    Memory = MEMORIES[request.param]
    yield request.param
    Memory = ReplayMemory
from protos import ProtocolError, decode, encode
from protos.experience import ObsSpec

H, W = 2, 3


def frames_of(values):
    """Frames whose every pixel holds its label, so stacks can be read back as labels."""
    return np.stack([np.full((H, W), v, np.uint8) for v in values]) if len(values) else np.zeros((0, H, W), np.uint8)


def chunk(actor, episode, seq, first, values, actions, terminal=False, truncated=False, rewards=None):
    n = len(actions)
    rewards = np.zeros(n, np.float32) if rewards is None else np.asarray(rewards, np.float32)
    meta = {"actor_id": actor, "episode_id": episode, "seq": seq, "first": first, "terminal": terminal,
            "truncated": truncated, "n_steps": n, "policy_version": 0, "chunk": seq}
    return decode(encode("experience", meta, {"frames": frames_of(values), "actions": np.asarray(actions, np.int32),
                                               "rewards": rewards, "raw_rewards": rewards}))


def labels(stack):
    return [int(f[0, 0]) for f in stack]


def all_transitions(replay):
    idx = np.arange(len(replay))
    idx = idx[replay._valid(idx)]
    return replay.gather(idx)


def make(history=3, per_step=3, capacity=100, frame_capacity=None, n_actions=4):
    spec = ObsSpec(H, W, history, per_step, n_actions)
    replay = Memory(capacity, history, (H, W), per_step, seed=0, frame_capacity=frame_capacity)
    return Fed(Assembler(replay, spec), spec), replay


def test_next_state_is_the_stack_after_the_action():
    asm, replay = make()
    # first stack 1,2,3 then two steps producing 4,5,6 and 7,8,9
    asm.add(chunk("a", 1, 0, True, [1, 2, 3, 4, 5, 6, 7, 8, 9], [0, 1], rewards=[1, -1]))
    t = all_transitions(replay)
    assert [labels(s) for s in t["states"]] == [[1, 2, 3], [4, 5, 6]]
    assert [labels(s) for s in t["next_states"]] == [[4, 5, 6], [7, 8, 9]]
    assert t["actions"].tolist() == [0, 1] and t["rewards"].tolist() == [1, -1]


def test_chunks_of_one_episode_continue_each_other():
    asm, replay = make()
    asm.add(chunk("a", 1, 0, True, [1, 2, 3, 4, 5, 6], [0]))
    asm.add(chunk("a", 1, 1, False, [7, 8, 9], [2]))
    t = all_transitions(replay)
    assert [labels(s) for s in t["states"]] == [[1, 2, 3], [4, 5, 6]]
    assert [labels(s) for s in t["next_states"]] == [[4, 5, 6], [7, 8, 9]]


def test_overlapping_stacks_when_action_repeat_is_shorter_than_history():
    asm, replay = make(history=4, per_step=1)
    asm.add(chunk("a", 1, 0, True, [1, 2, 3, 4, 5, 6], [0, 1]))
    t = all_transitions(replay)
    assert [labels(s) for s in t["states"]] == [[1, 2, 3, 4], [2, 3, 4, 5]]
    assert [labels(s) for s in t["next_states"]] == [[2, 3, 4, 5], [3, 4, 5, 6]]


def test_interleaved_actors_never_mix_their_frames():
    asm, replay = make(history=2, per_step=1)
    asm.add(chunk("a", 1, 0, True, [10, 11, 12], [0]))
    asm.add(chunk("b", 7, 0, True, [50, 51, 52], [1]))
    asm.add(chunk("a", 1, 1, False, [13], [0]))
    asm.add(chunk("b", 7, 1, False, [53], [1]))
    t = all_transitions(replay)
    for s, n in zip(t["states"], t["next_states"]):
        group = {lab // 10 for lab in labels(s) + labels(n)}
        assert len(group) == 1
    assert sorted(map(labels, t["next_states"])) == [[11, 12], [12, 13], [51, 52], [52, 53]]


def test_stack_never_straddles_an_episode_start():
    asm, replay = make(history=3, per_step=1)
    asm.add(chunk("a", 1, 0, True, [1, 2, 3, 4], [0], terminal=False, truncated=True))
    asm.add(chunk("a", 2, 0, True, [20, 21, 22, 23], [1]))
    t = all_transitions(replay)
    assert labels(t["states"][1]) == [20, 21, 22]  # not [3, 4, 20] or similar


def test_terminal_stops_bootstrap_and_truncation_does_not():
    asm, replay = make()
    asm.add(chunk("a", 1, 0, True, [1, 2, 3, 4, 5, 6], [0, 1], terminal=True))
    asm.add(chunk("a", 2, 0, True, [7, 8, 9, 10, 11, 12], [2], truncated=True))
    t = all_transitions(replay)
    assert t["terminals"].tolist() == [False, True, False]
    assert replay.truncations[:3].tolist() == [False, False, True]
    assert labels(t["next_states"][2]) == [10, 11, 12]  # truncated: a real next state


def test_chunk_that_skips_a_sequence_number_is_rejected_and_the_stream_waits_for_its_own():
    asm, replay = make()
    asm.add(chunk("a", 1, 0, True, [1, 2, 3, 4, 5, 6], [0]))
    size, frames = len(replay), replay.next_frame_id
    for stray in (chunk("a", 1, 2, False, [7, 8, 9], [0]),  # skips seq 1
                  chunk("a", 9, 1, False, [7, 8, 9], [0])):  # another episode under a's id (forged, or a bug)
        with pytest.raises(ProtocolError, match="bad_sequence"):
            asm.add(stray)
    assert (len(replay), replay.next_frame_id) == (size, frames)
    asm.add(chunk("a", 1, 1, False, [7, 8, 9], [1]))  # a's own next chunk still continues its episode
    t = all_transitions(replay)
    assert labels(t["states"][1]) == [4, 5, 6] and labels(t["next_states"][1]) == [7, 8, 9]


def test_rejected_chunk_leaves_replay_untouched():
    asm, replay = make(n_actions=2)
    asm.add(chunk("a", 1, 0, True, [1, 2, 3, 4, 5, 6], [0]))
    before = (len(replay), replay.next_frame_id, replay.ring.array(replay.next_frame_id).copy())
    with pytest.raises(ProtocolError):
        asm.add(chunk("a", 1, 1, False, [7, 8, 9], [5]))  # action out of range
    with pytest.raises(ProtocolError):
        asm.add(chunk("b", 3, 0, True, [1, 2, 3, 4, 5], [0]))  # one frame short
    assert (len(replay), replay.next_frame_id) == before[:2]
    assert np.array_equal(replay.ring.array(replay.next_frame_id), before[2])


def test_wraparound_keeps_only_transitions_whose_frames_survive():
    # 6 frame slots: each episode writes 3 + 3 frames; older transitions lose their frames.
    asm, replay = make(history=3, per_step=3, capacity=10, frame_capacity=6)
    for e in range(4):
        base = 10 * (e + 1)
        asm.add(chunk("a", e, 0, True, [base + i for i in range(6)], [e % 4], truncated=True))
    t = all_transitions(replay)
    assert [labels(s) for s in t["states"]] == [[40, 41, 42]]
    assert [labels(n) for n in t["next_states"]] == [[43, 44, 45]]
    batch = replay.sample(32)  # sampling only ever returns the surviving transition
    assert all(labels(s) == [40, 41, 42] for s in batch["states"])


def test_transition_ring_overwrites_oldest_first():
    asm, replay = make(history=1, per_step=1, capacity=3)
    asm.add(chunk("a", 1, 0, True, [1, 2, 3, 4, 5, 6], [0, 1, 2, 3, 0]))
    assert len(replay) == 3 and replay.added == 5
    t = all_transitions(replay)
    assert sorted(map(labels, t["states"])) == [[3], [4], [5]]


def filled(capacity=50, frame_capacity=None):
    asm, replay = make(capacity=capacity, frame_capacity=frame_capacity)
    label = 1
    for ep in range(12):
        n, terminal = 3 + ep % 4, ep % 2 == 0
        values = list(range(label, label + 3 + 3 * (n - terminal)))
        label += len(values)
        asm.add(chunk("a", ep, 0, True, [v % 250 for v in values], [i % 4 for i in range(n)], terminal=terminal,
                      truncated=not terminal, rewards=np.arange(n) * 0.5))
    return asm, replay


def same_memory(replay, fresh) -> None:
    """fresh holds what replay holds: its counters and every transition."""
    assert (len(fresh), fresh.cursor, fresh.added, fresh.next_frame_id) == \
           (len(replay), replay.cursor, replay.added, replay.next_frame_id)
    a, b = all_transitions(replay), all_transitions(fresh)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


def test_a_snapshot_restores_the_same_memory_and_samples_alike():
    _, replay = filled()
    snap = replay.snapshot()
    _, fresh = make(capacity=50)
    fresh.restore(snap)
    same_memory(replay, fresh)
    fresh.rng.bit_generator.state = replay.rng.bit_generator.state
    x, y = replay.sample(16), fresh.sample(16)
    for k in x:
        np.testing.assert_array_equal(x[k], y[k])


OLD_ORDER = ("next_frame_id", "size", "cursor", "added", "capacity", "frame_capacity", "history")


def old_layout(snap):
    """The snapshot as the code before named counters wrote it: one int64 array "counters" in
    OLD_ORDER (that code's ReplayCounters' field order) instead of one array per counter."""
    old = {k: v for k, v in snap.items() if not k.startswith("counters/")}
    old["counters"] = np.array([snap["counters/" + k] for k in OLD_ORDER], np.int64)
    return old


@pytest.mark.parametrize("layout", ["named", "positional"])
def test_a_snapshot_on_disk_restores_in_either_counters_layout(tmp_path, layout):
    _, replay = filled()  # wrapped: size 50, cursor 4, 54 added, all different
    snap = replay.snapshot()
    assert "counters" not in snap and {k: int(snap["counters/" + k]) for k in ("size", "cursor", "added")} == \
           {"size": 50, "cursor": 4, "added": 54}
    digest = save_arrays(str(tmp_path), "replay.npz", old_layout(snap) if layout == "positional" else snap)
    back = load_arrays(str(tmp_path / "replay.npz"), digest, mapped=("frames", "frame_blocks"))
    assert ("counters" in back) == (layout == "positional") and \
           sum(k.startswith("counters/") for k in back) == (0 if layout == "positional" else len(OLD_ORDER))
    _, fresh = make(capacity=50)
    fresh.restore(back)
    same_memory(replay, fresh)
    assert fresh.snapshot().keys() == snap.keys()  # written back by name


COUNTER_DAMAGE = ["counter_missing", "counter_unknown", "counter_float", "counter_not_scalar", "counter_negative",
                  "history_zero", "both_layouts", "old_counters_short", "old_counters_float"]


@pytest.mark.parametrize("damage", ["other_capacity", "ids_beyond_frames", "wrong_dtype", "missing", "bad_counters",
                                    *COUNTER_DAMAGE])
def test_a_snapshot_that_does_not_fit_is_refused_and_leaves_the_memory_untouched(damage):
    _, replay = filled()
    snap = {k: v.copy() for k, v in replay.snapshot().items()}
    capacity = 50
    if damage == "other_capacity":
        capacity = 60
    elif damage == "ids_beyond_frames":
        snap["next_ids"][0, 0] = replay.next_frame_id + 5
    elif damage == "wrong_dtype":
        snap["actions"] = snap["actions"].astype(np.float64)
    elif damage == "missing":
        del snap["rewards"]
    elif damage == "bad_counters":
        snap["counters/cursor"] = np.array(999, np.int64)  # outside the memory
    elif damage == "counter_missing":
        del snap["counters/added"]
    elif damage == "counter_unknown":
        snap["counters/extra"] = np.array(1, np.int64)
    elif damage == "counter_float":
        snap["counters/size"] = snap["counters/size"].astype(np.float64)
    elif damage == "counter_not_scalar":
        snap["counters/size"] = snap["counters/size"].reshape(1)
    elif damage == "counter_negative":
        snap["counters/next_frame_id"] = np.array(-1, np.int64)
    elif damage == "history_zero":
        snap["counters/history"] = np.array(0, np.int64)
    elif damage == "both_layouts":
        snap["counters"] = old_layout(snap)["counters"]
    elif damage == "old_counters_short":
        snap = old_layout(snap)
        snap["counters"] = snap["counters"][:-1]
    else:
        snap = old_layout(snap)
        snap["counters"] = snap["counters"].astype(np.float64)
    _, fresh = make(capacity=capacity)
    with pytest.raises(ValueError, match="counter" if damage in COUNTER_DAMAGE or damage == "bad_counters" else None):
        fresh.restore(snap)
    assert len(fresh) == 0 and fresh.next_frame_id == 0


# -- n-step returns (--dqn.n_step) -----------------------------------------------------------
def n_step_of(replay, n, gamma=0.5):
    """Every valid transition's n-step target parts, in insertion order."""
    idx = np.arange(len(replay))
    last, returns, discounts = replay.follow(idx, n, gamma)
    return [labels(s) for s in replay.gather(last)["next_states"]], returns.tolist(), discounts.tolist(), \
        replay.terminals[last].tolist()


def test_n_step_returns_sum_an_episodes_rewards_across_chunks_and_stop_at_its_end():
    asm, replay = make(history=2, per_step=1)
    asm.add(chunk("a", 1, 0, True, [1, 2, 3, 4], [0, 1], rewards=[1, 2]))
    asm.add(chunk("b", 9, 0, True, [50, 51, 52], [0], rewards=[100]))  # another actor between
    asm.add(chunk("a", 1, 1, False, [], [2], rewards=[4], terminal=True))
    nexts, returns, discounts, terminals = n_step_of(replay, 3)
    # a's steps: r = 1, 2, 4, the last one terminal; b's one step in slot 2
    assert returns == [1 + 0.5 * 2 + 0.25 * 4, 2 + 0.5 * 4, 100, 4]
    assert discounts == [0.125, 0.25, 0.5, 0.5]
    assert terminals == [True, True, False, True]
    assert nexts[2] == [51, 52]
    # n = 2 stops after two steps and bootstraps from the stack two steps on
    nexts, returns, discounts, terminals = n_step_of(replay, 2)
    assert returns[0] == 1 + 0.5 * 2 and discounts[0] == 0.25 and nexts[0] == [3, 4] and not terminals[0]


def test_n_step_bootstraps_at_a_truncation_and_never_crosses_into_the_next_episode():
    asm, replay = make(history=2, per_step=1)
    asm.add(chunk("a", 1, 0, True, [1, 2, 3, 4], [0, 1], rewards=[1, 1], truncated=True))
    asm.add(chunk("a", 2, 0, True, [10, 11, 12], [0], rewards=[7]))
    nexts, returns, discounts, terminals = n_step_of(replay, 5)
    assert returns[:2] == [1.5, 1.0] and nexts[:2] == [[3, 4], [3, 4]] and terminals[:2] == [False, False]
    assert returns[2] == 7


def test_n_step_stops_where_the_next_transition_was_overwritten():
    asm, replay = make(history=1, per_step=1, capacity=3)
    asm.add(chunk("a", 1, 0, True, [1, 2, 3], [0, 0], rewards=[1, 1]))  # slots 0, 1
    asm.add(chunk("b", 2, 0, True, [20, 21], [0], rewards=[5]))  # slot 2
    asm.add(chunk("c", 3, 0, True, [30, 31], [0], rewards=[9]))  # slot 0 again: a's step 0 is gone
    # a's step 1 (slot 1) has no successor; b's has none either; c's slot 0 is not a's anymore
    assert replay.follow(np.array([1]), 3, 0.5)[1].tolist() == [1.0]
    # and a link to a slot since reused is never followed: a's old link 0 -> 1 went with slot 0
    assert replay.follow(np.array([0]), 3, 0.5)[1].tolist() == [9.0]


def test_one_step_sampling_is_unchanged_by_the_links():
    batches = []
    for n_step in (None, 1):
        asm, replay = make(history=2, per_step=1)
        asm.add(chunk("a", 1, 0, True, [1, 2, 3, 4], [0, 1], rewards=[1, 2]))
        batches.append(replay.sample(8) if n_step is None else replay.sample(8, n_step=n_step))
    a, b = batches
    assert "discounts" not in b and all(np.array_equal(a[k], b[k]) for k in a)


def test_a_snapshot_keeps_the_links_and_one_without_them_still_restores():
    asm, replay = make(history=2, per_step=1)
    asm.add(chunk("a", 1, 0, True, [1, 2, 3, 4], [0, 1], rewards=[1, 2]))
    snap = replay.snapshot()
    fresh = Memory(replay.capacity, 2, (H, W), 1, frame_capacity=replay.frame_capacity)
    fresh.restore(snap)
    assert fresh.follow(np.array([0]), 2, 0.5)[1].tolist() == [2.0]
    older = {k: v for k, v in snap.items() if k not in ReplayMemory.LINKS}
    fresh.restore(older)
    assert fresh.follow(np.array([0]), 2, 0.5)[1].tolist() == [1.0]  # one-step until new links
    bad = dict(snap, next_slots=np.array([5, -1], np.int64))
    with pytest.raises(ValueError, match="link"):
        fresh.restore(bad)
