"""How many actor processes `doomfleet train` starts beside its learner when --workers is not
given: A3C's 16 games (the thesis's 16 learning threads) in as few processes as
--run.games_per_actor allows; DQN one process per core; a baseline none."""
from common.config import Config
from common.cores import available_cores
from doomfleet.cli import actor_processes


def config(algo: str, games: int = 1) -> Config:
    cfg = Config()
    cfg.run.algo, cfg.run.games_per_actor = algo, games
    return cfg


def test_a3c_plays_the_thesis_16_games_in_as_few_processes_as_the_games_per_actor_allow():
    assert actor_processes(config("a3c")) == 16
    assert actor_processes(config("a3c", 4)) == 4
    assert actor_processes(config("a3c", 5)) == 4  # 20 games: none of the 16 left out
    assert actor_processes(config("a3c", 64)) == 1


def test_dqn_starts_a_process_per_core_a_baseline_none_and_workers_asked_for_win():
    assert actor_processes(config("dqn")) == actor_processes(config("dqn", 4)) == available_cores()
    assert actor_processes(config("random")) == 0
    assert actor_processes(config("a3c", 4), workers=2) == actor_processes(config("dqn"), workers=2) == 2
    assert actor_processes(config("random"), workers=2) == 0
