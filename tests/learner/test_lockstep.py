"""A learner's place in its group and rank 0's placing of new actors (learner/lockstep.py):
by the fewest live actors per rank, counting the placements the group's turns do not show yet."""
from learner.lockstep import Placer


def placer(size=2):
    return Placer(size, lambda r: f"tcp://learner-{r}:{29500 + 10 * r}", settle_s=10.0)


def test_actors_arriving_between_two_turns_are_spread_over_the_ranks():
    p = placer(3)
    assert [p(0.0), p(0.1), p(0.2), p(0.3)] == [None, "tcp://learner-1:29510", "tcp://learner-2:29520", None]


def test_a_placement_is_counted_until_a_turn_shows_its_rank_grow():
    p = placer()
    assert p(0.0) is None and p(0.1) == "tcp://learner-1:29510"
    p.counted([1, 0])  # rank 0's shows; the one sent to rank 1 has not said hello there yet
    assert p.pending == [(0.1, 1)]
    assert p(0.5) is None  # 1 and 1: the tie stays on rank 0
    p.counted([2, 1])
    assert p.pending == []
    assert p(1.0) == "tcp://learner-1:29510"


def test_a_placement_that_never_shows_is_forgotten_after_settle_s():
    p = placer()
    p.counted([3, 0])
    assert p(0.0) == "tcp://learner-1:29510"
    assert p(1.0) == "tcp://learner-1:29510"  # 3 against 1 + 1
    assert p(20.0) == "tcp://learner-1:29510" and p.pending == [(20.0, 1)]  # the two before settled


def test_the_least_loaded_rank_gets_the_newcomer_whatever_its_number():
    p = placer(4)
    p.counted([2, 2, 0, 1])
    assert p(0.0) == "tcp://learner-2:29520"
    assert p(0.1) == "tcp://learner-2:29520"
    assert p(0.2) == "tcp://learner-3:29530"  # 2, 2, 2, 1


def group_config(**group):
    from common.config import Config

    cfg = Config()
    for k, v in group.items():
        setattr(cfg.group, k, v)
    return cfg


def test_where_a_learner_stands_from_its_flags_or_torchruns_variables():
    import pytest

    from common.config import ConfigError
    from learner.lockstep import place

    assert place(group_config(), {}) is None  # a single learner
    at = place(group_config(learners=2, rank=1), {})
    assert (at.rank, at.size, at.rendezvous, at.lead) == (1, 2, "tcp://127.0.0.1:5564", False)  # --service.port + 9
    torchrun = {"WORLD_SIZE": "4", "RANK": "3", "MASTER_ADDR": "h", "MASTER_PORT": "1", "TORCHELASTIC_RUN_ID": "x"}
    at = place(group_config(), torchrun)
    assert (at.rank, at.size, at.rendezvous) == (3, 4, "env://")
    # another launcher's WORLD_SIZE (SLURM's, accelerate's) leaves a single learner single
    assert place(group_config(), {k: v for k, v in torchrun.items() if k != "TORCHELASTIC_RUN_ID"}) is None
    for bad in (dict(learners=2, rank=2), dict(learners=2, addresses="tcp://a:1,tcp://b:2,tcp://c:3"),
                dict(learners=2, addresses="tcp://{host}:{port}"), dict(learners=2, rendezvous="udp://x:1")):
        with pytest.raises(ConfigError):
            place(group_config(**bad), {})


def test_each_ranks_address_from_a_template_or_a_list():
    from learner.lockstep import rank_address

    assert rank_address("tcp://learner-{rank}.learner:{port}", 1, 5565) == "tcp://learner-1.learner:5565"
    assert rank_address("tcp://gpu1:5555, tcp://gpu2:5555", 1, 5565) == "tcp://gpu2:5555"
