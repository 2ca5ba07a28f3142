"""The real ViZDoom environment with the thesis's preprocessing."""
import numpy as np
import pytest
import vizdoom as vzd

from actor.env import THESIS_BUTTONS, DoomEnv, EnvError
from common.config import EnvConfig
from common.preprocess import grayscale_downsample


@pytest.fixture
def basic():
    env = DoomEnv(EnvConfig(scenario="basic", max_episode_frames=0), seed=3)
    yield env
    env.close()


def test_deathmatch_has_the_thesis_actions_and_observation_shape():
    env = DoomEnv(EnvConfig(), seed=1)
    try:
        assert env.action_names == THESIS_BUTTONS
        spec = env.obs_spec()
        assert (spec.height, spec.width, spec.history, spec.frames_per_step, spec.n_actions) == (60, 80, 6, 6, 7)
        first = env.reset()
        assert first.shape == (6, 60, 80) and first.dtype == np.uint8
    finally:
        env.close()


def test_observation_frames_are_the_preprocessed_screen(basic):
    basic.reset()
    r = basic.step(0)
    screen = basic.game.get_state().screen_buffer  # planar (CRCGCB): channels first
    assert screen.shape == (3, 120, 160)
    # the reference: the channel average of each 2x2 block of the RGB image
    assert np.array_equal(r.frames[-1], grayscale_downsample(screen.transpose(1, 2, 0), 2))
    # action repeat 6 = history 6: the new stack is exactly the six frames of this step
    assert np.array_equal(basic.stack, r.frames)


def test_reward_is_the_sign_of_the_repeated_frames_reward(basic):
    basic.reset()
    r = basic.step(basic.action_names.index("MOVE_LEFT"))  # no shot: living reward -1 per tic
    assert r.raw_reward == pytest.approx(-6.0)
    assert r.reward == -1.0


def test_time_limit_truncates_with_a_next_state():
    # deathmatch: nothing can end the episode in its first 17 tics
    env = DoomEnv(EnvConfig(max_episode_frames=12), seed=0)
    try:
        env.reset()  # 6 frames: the start screen and 5 tics of one random action
        assert env.game.get_episode_timeout() == 0  # the limit is ours, not ViZDoom's
        r1 = env.step(env.action_names.index("TURN_LEFT"))
        r2 = env.step(env.action_names.index("TURN_RIGHT"))
        assert not r1.truncated and not r1.terminal
        assert r2.truncated and not r2.terminal and r2.frames.shape == (6, 60, 80)
    finally:
        env.close()


def test_game_over_is_terminal_without_frames(basic):
    rng = np.random.default_rng(0)
    for _ in range(40):
        basic.reset()
        while True:
            r = basic.step(int(rng.integers(3)))
            if r.terminal or r.truncated:
                break
        if r.terminal:
            assert r.frames.shape == (0, 60, 80) and not r.truncated
            return
    pytest.fail("no episode of basic ended by killing the monster in 40 random episodes")


def test_frame_skip_advances_that_many_tics_per_frame():
    env = DoomEnv(EnvConfig(scenario="basic", max_episode_frames=0, frame_skip=4, action_repeat=1, history=4), seed=0)
    try:
        env.reset()
        t0 = env.game.get_episode_time()
        r = env.step(0)
        assert env.game.get_episode_time() - t0 == 4
        assert r.frames.shape == (1, 60, 80)
    finally:
        env.close()


def test_unknown_scenario_names_the_bundled_ones():
    with pytest.raises(EnvError, match="deathmatch"):
        DoomEnv(EnvConfig(scenario="no_such_map"))


def test_a_cfg_path_runs_with_its_own_buttons():
    import os

    import vizdoom

    env = DoomEnv(EnvConfig(scenario=os.path.join(vizdoom.scenarios_path, "defend_the_center.cfg")), seed=0)
    try:
        assert env.action_names == ["TURN_LEFT", "TURN_RIGHT", "ATTACK"]
        assert env.reset().shape == (6, 60, 80)
    finally:
        env.close()


def test_engine_grayscale_option_gives_the_same_shapes_and_the_block_average():
    env = DoomEnv(EnvConfig(grayscale="engine"), seed=0)  # deathmatch: nothing ends it this early
    try:
        env.reset()
        r = env.step(env.action_names.index("TURN_LEFT"))
        screen = env.game.get_state().screen_buffer
        assert screen.shape == (120, 160)
        want = ((screen.reshape(60, 2, 80, 2).astype(int).sum(axis=(1, 3)) + 2) // 4).astype(np.uint8)
        assert np.array_equal(r.frames[-1], want)
    finally:
        env.close()


def test_a_padded_first_stack_plays_no_tic_and_repeats_the_first_screen():
    cfg = EnvConfig(scenario="basic", max_episode_frames=0, first_stack="pad", history=4, action_repeat=1,
                    frame_skip=4)
    env = DoomEnv(cfg, seed=3)
    try:
        first = env.reset()
        assert env.frames_played == 0 and env.episode_raw_score == 0.0  # basic charges every tic: none played
        assert first.shape == (4, 60, 80) and all(np.array_equal(f, first[0]) for f in first)
        screen = env.game.get_state().screen_buffer
        assert np.array_equal(first[0], grayscale_downsample(screen.transpose(1, 2, 0), 2))
        r = env.step(env.action_names.index("MOVE_LEFT"))
        assert env.frames_played == 1 and r.frames.shape == (1, 60, 80)
        assert np.array_equal(env.stack[:3], first[1:]) and np.array_equal(env.stack[3], r.frames[0])
    finally:
        env.close()


def test_reward_scale_applies_after_the_clip():
    env = DoomEnv(EnvConfig(scenario="basic", max_episode_frames=0, reward_clip="none", reward_scale=0.01), seed=3)
    try:
        env.reset()
        r = env.step(env.action_names.index("MOVE_LEFT"))  # six tics of -1
        assert r.raw_reward == pytest.approx(-6.0) and r.reward == pytest.approx(-0.06)
    finally:
        env.close()


def test_ammo_cost_charges_each_round_spent_and_leaves_the_raw_score_alone():
    cfg = dict(scenario="defend_the_center", frame_skip=4, action_repeat=1, history=4, reward_clip="none",
               first_stack="random")
    env = DoomEnv(EnvConfig(**cfg, ammo_cost=0.25), seed=5)
    try:
        env.reset()  # a random first stack: what it spends is not charged
        before = env.game.get_game_variable(vzd.GameVariable.AMMO2)
        charged, raw, start = 0.0, 0.0, env.episode_raw_score
        for _ in range(30):
            r = env.step(env.action_names.index("ATTACK"))
            charged += r.reward - r.raw_reward
            raw += r.raw_reward
            if r.terminal:
                break
        spent = before - env.game.get_game_variable(vzd.GameVariable.AMMO2)
        assert spent >= 3  # the pistol fired several rounds
        assert charged == pytest.approx(-0.25 * spent)
        assert env.episode_raw_score - start == pytest.approx(raw)  # the game's own reward, unshaped
        for _ in range(10):  # turning spends nothing
            r = env.step(env.action_names.index("TURN_LEFT"))
            assert r.reward == pytest.approx(r.raw_reward)
    finally:
        env.close()


def test_evaluation_games_never_share_an_engine_seed_with_training_games():
    """Whatever the seeds given, a training game's engine seed and an evaluation's never meet:
    the evaluations report on games no actor trained on."""
    from actor.env import EVAL_SEEDS, engine_seed

    seeds = [0, 1, 12346, EVAL_SEEDS - 1, EVAL_SEEDS, EVAL_SEEDS + 12346, 2**31 + 7, 2**61 + 3]
    training, evaluation = {engine_seed(s) for s in seeds}, {engine_seed(s, evaluation=True) for s in seeds}
    assert not training & evaluation
    assert all(0 <= s < EVAL_SEEDS for s in training) and all(EVAL_SEEDS <= s < 2**31 for s in evaluation)
    cfg = EnvConfig(scenario="basic")
    for evaluation, seed in ((False, EVAL_SEEDS + 12346), (True, 12346)):
        env = DoomEnv(cfg, seed, evaluation=evaluation)
        try:  # the engine is given the seed of its kind
            assert env.game.get_seed() == engine_seed(seed, evaluation)
        finally:
            env.close()
