"""The envs read through a lab's instrument (``instrument=``, SPEC §12)."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import fourrrr  # noqa: F401 - registers the envs


@pytest.mark.parametrize("instrument", ["tracker-1smr", "camera-3marker"])
def test_an_instrument_env_passes_both_checkers(instrument):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    check_env(gym.make("FourRRR-v0", instrument=instrument, backend="analytic").unwrapped, skip_render_check=True)
    sb3_check_env(gym.make("PlanarRRR-v0", instrument=instrument, backend="analytic").unwrapped)


def test_the_reward_is_what_one_point_reads_at_the_tool():
    """K = 1: the reward is the tool point's position error as the instrument reads it, in its frame
    (no orientation term: it reads none); the reading is the true tool point to within its noise."""
    env = gym.make("FourRRR-v0", instrument="tracker-1smr", backend="analytic")
    env.reset(seed=11)
    u = env.unwrapped
    for _ in range(5):
        _, reward, _, _, info = env.step(np.zeros(4, dtype=np.float32))
        err = info["measured_pose"] - info["target_pose"]
        assert abs(err[2]) < 1e-12  # phi is not read (the target's stands for it)
        assert math.isclose(reward, -math.hypot(err[0], err[1]) / u.reward_scale_mm, rel_tol=1e-9)
        noise = np.hypot(*(info["measured_pose"][:2] - info["true_pose"][:2]))
        assert noise < 6 * 1.2e-3  # the file's σ 1.2 µm per axis: six σ
        # the target is the base-frame one's place in the instrument's frame, metres away
        assert np.hypot(*info["target_pose"][:2]) > 1000.0


def test_two_seeded_instrument_envs_roll_out_alike():
    a = gym.make("FourRRR-v0", instrument="camera-3marker", instrument_setup_seed=4, backend="analytic")
    b = gym.make("FourRRR-v0", instrument="camera-3marker", instrument_setup_seed=4, backend="analytic")
    oa, _ = a.reset(seed=5)
    ob, _ = b.reset(seed=5)
    assert np.array_equal(oa, ob)
    rng = np.random.default_rng(0)
    for _ in range(4):
        act = rng.uniform(-1, 1, size=4).astype(np.float32)
        ra, rb = a.step(act), b.step(act)
        assert np.array_equal(ra[0], rb[0]) and ra[1] == rb[1]
        assert np.array_equal(ra[4]["measured_pose"], rb[4]["measured_pose"])


def test_a_bad_instrument_option_is_one_line():
    with pytest.raises(Exception, match="instrument_setup_seed"):
        gym.make("FourRRR-v0", instrument="tracker-1smr", instrument_setup_seed=-1)
    with pytest.raises(Exception, match="no such instrument file"):
        gym.make("FourRRR-v0", instrument="no-such-instrument")


def test_reset_options_complex_actions_and_a_nan_episode_length_are_one_line():
    """Issue 28, class 9: reset options were silently ignored, a complex action lost its imaginary part
    (a ComplexWarning), episode_length=nan was a bare ValueError."""
    import warnings

    from fourrrr.errors import InputError

    env = gym.make("FourRRR-v0", backend="analytic")
    with pytest.raises(InputError, match="takes no reset options, got 'episode_length'"):
        env.reset(seed=0, options={"episode_length": 3})
    obs, _ = env.reset(seed=0, options={})  # what SB3's vector envs pass
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(InputError, match="complex"):
            env.step(np.array([0.1 + 1j, 0.0, 0.0, 0.0]))
    for bad in (float("nan"), float("inf"), "5", 2.5):
        with pytest.raises(InputError, match="episode_length must be an integer"):
            gym.make("FourRRR-v0", backend="analytic", episode_length=bad)
    assert gym.make("FourRRR-v0", backend="analytic", episode_length=3.0).unwrapped.episode_length == 3
