"""The learner's actor table on its own: registration, keys, heartbeats, liveness, credits,
forgetting the long silent, the metrics figures and actors.json."""
import json
import time

from conftest import wait_until

from learner.actors import ActorSeeds, ActorTable

BEAT = {"frames": 120, "version": 3, "restarts": 1, "dropped": 2, "blocked_s": 0.5, "rejected": 4}


def test_a_heartbeat_counts_only_for_a_registered_actor():
    t = ActorTable(timeout_s=10)
    assert not t.heartbeat("a", BEAT, None)
    assert t.hello("a", "host", 7, None) is None and "a" in t
    assert t.heartbeat("a", BEAT, None)
    assert t.get("a")["frames"] == 120 and t.get("a")["version"] == 3


def test_with_keys_an_actor_id_belongs_to_the_key_that_registered_it():
    t = ActorTable(timeout_s=10, bind_keys=True)
    assert t.hello("a", "host", 7, "key-1") is None
    assert t.hello("a", "host", 7, "key-2") == "wrong_peer"
    assert t.owns("a", "key-1") and not t.owns("a", "key-2") and not t.owns("b", "key-1")
    assert not t.heartbeat("a", BEAT, "key-2") and t.heartbeat("a", BEAT, "key-1")
    assert ActorTable(timeout_s=10).hello("a", "h", 1, None) is None  # without keys anyone may re-register


def test_liveness_figures_and_forgetting_the_long_silent():
    t = ActorTable(timeout_s=0.2)
    start = time.monotonic()  # no later than a's and b's last signs of life
    t.hello("a", "h", 1, None)
    t.hello("b", "h", 2, None)
    t.heartbeat("a", BEAT, None)
    figs = t.figures()
    assert figs["actors/live"] == 2 and figs["actors/game_restarts"] == 1 and figs["actors/dropped"] == 2
    assert figs["actors/version_min"] == 0 and figs["actors/version_max"] == 3
    wait_until(lambda: t.figures()["actors/live"] == 0, 10, "both actors silent past the 0.2 s timeout", every=0.02)
    assert time.monotonic() - start >= 0.2  # not before the timeout
    t.credited("b", alive=True)  # a valid chunk shows b alive
    t.credited("a", alive=False)  # a rejected one does not
    assert [a["pid"] for a in t.live()] == [2]
    assert t.figures()["actors/live"] == 1
    assert t.prune() == 0  # silent, not yet for long
    pruned = []  # (when, how many) of each prune that forgot someone
    def forgotten():
        n = t.prune()
        if n:
            pruned.append((time.monotonic() - start, n))
        return len(t) == 0
    wait_until(forgotten, 20, "both actors forgotten", every=0.02)
    assert sum(n for _, n in pruned) == 2
    assert pruned[0][0] >= 2.0  # forgotten after 10 timeouts of silence (2 s), not sooner


def test_the_table_is_bounded_and_drops_the_longest_silent():
    t = ActorTable(timeout_s=10, max_actors=3)
    for i in range(4):
        t.hello(f"a{i}", "h", i, None)
        seen = t.get(f"a{i}")["seen"]
        wait_until(lambda: time.monotonic() > seen, 1, "the clock to move on", every=0.001)  # a strict order
    assert len(t) == 3 and "a0" not in t
    assert sorted(t.actors) == ["a1", "a2", "a3"]


def test_actors_json_lists_every_known_actor(tmp_path):
    t = ActorTable(timeout_s=10)
    t.hello("a", "h", 1, None)
    t.credited("a")
    path = str(tmp_path / "actors.json")
    t.write(path, weights_version=9)
    data = json.load(open(path))
    assert data["weights_version"] == 9
    (row,) = data["actors"]
    assert row["actor_id"] == "a" and row["alive"] and row["credits"] == 1 and "key" not in row


def test_every_actor_a_learner_welcomes_gets_a_seed_of_its_own():
    """Distinct across the actors of one start, across starts of one run directory, across the
    ranks of a group and across runs; the same for the same run, rank and start."""
    def given(run_seed, rank, start, n=200):
        seeds = ActorSeeds(run_seed, rank, start)
        return [seeds() for _ in range(n)]

    every = [s for run in (1, 2) for rank in (0, 1) for start in (1, 2, 3) for s in given(run, rank, start)]
    assert len(set(every)) == len(every) == 2 * 2 * 3 * 200
    assert all(type(s) is int and 0 <= s < 2**62 for s in every)
    assert given(1, 0, 1) == given(1, 0, 1)  # drawn, not random: a run's seed names its actors' seeds
    # ViZDoom takes a seed modulo 2**31: the games still differ there
    assert len({s % 2**31 for s in every}) == len(every)
