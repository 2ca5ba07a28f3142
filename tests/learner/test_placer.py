"""Rank 0's placing of new actors in a learner group (learner/lockstep.Placer): by the fewest
live actors per rank, counting the placements the group's turns do not show yet."""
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
