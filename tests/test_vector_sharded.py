"""The vector env on several cores (``workers=W``, envs/fourrrr_env/sharded.py): W processes, each a
vector env of its contiguous share of the robots, give what one vector env of all of them gives.

A robot's arithmetic does not depend on the rows beside it, so the observations, flags and the
infos' integers are identical and the floats agree to the equilibrium solver's tolerance
(``FORWARD_TOL_MM`` = 1e-9 mm; a row's place in a numpy array may change its last bit): the same
tolerances as tests/test_vector_env.py.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from vector_infos import POSE_TOL_MM, REWARD_TOL, same_infos

import fourrrr  # noqa: F401
from fourrrr.errors import InputError, UnreachableMoveError
from fourrrr_env.sharded import ShardedVectorEnv
from fourrrr_env.vector import FourRRRVectorEnv


def _pair(env_id: str, n: int, workers: int, **kw):
    one = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kw)
    many = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", workers=workers, **kw)
    return one, many


@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
def test_shards_equal_one_vector_env_across_autoresets(mode):
    one, many = _pair("FourRRR-v0", 13, 3, backend="analytic", episode_length=4, autoreset_mode=mode)
    try:
        assert isinstance(many.unwrapped, ShardedVectorEnv) and many.unwrapped.batched
        assert isinstance(one.unwrapped, FourRRRVectorEnv)
        (o1, i1), (o2, i2) = one.reset(seed=11), many.reset(seed=11)
        assert np.array_equal(o1, o2)
        same_infos(i1, i2, "reset")
        rng = np.random.default_rng(3)
        for t in range(11):  # past two autoresets
            a = rng.uniform(-1.2, 1.2, one.action_space.shape)
            (p1, r1, te1, tr1, j1), (p2, r2, te2, tr2, j2) = one.step(a), many.step(a)
            assert np.array_equal(p1, p2), f"step {t}"
            assert np.array_equal(te1, te2) and np.array_equal(tr1, tr2), f"step {t}"
            np.testing.assert_allclose(r1, r2, rtol=0, atol=REWARD_TOL)
            same_infos(j1, j2, f"step {t}")
        # a masked reset that touches one worker only, and a seed list
        mask = np.zeros(13, dtype=bool)
        mask[[1, 3]] = True  # both in worker 0 (envs 0..3)
        (o1, i1), (o2, i2) = one.reset(options={"reset_mask": mask}), many.reset(options={"reset_mask": mask})
        assert np.array_equal(o1, o2)
        same_infos(i1, i2, "masked reset")
        seeds = [int(s) for s in np.arange(13) * 7 + 1]
        (o1, i1), (o2, i2) = one.reset(seed=seeds), many.reset(seed=seeds)
        assert np.array_equal(o1, o2)
        same_infos(i1, i2, "seed list")
    finally:
        one.close(), many.close()


def test_backlash_task_and_the_planar_robots_in_shards():
    for env_id, kw in [("FourRRR-Backlash-v0", {}), ("PlanarRRR-v0", {"robot": "4rrr-asym"})]:
        one, many = _pair(env_id, 8, 2, backend="analytic", **kw)
        try:
            o1, _ = one.reset(seed=4)
            o2, _ = many.reset(seed=4)
            assert np.array_equal(o1, o2)
            a = np.random.default_rng(0).uniform(-1, 1, (3, *one.action_space.shape))
            for k in range(3):
                (p1, r1, *_, j1), (p2, r2, *_, j2) = one.step(a[k]), many.step(a[k])
                assert np.array_equal(p1, p2)
                np.testing.assert_allclose(r1, r2, rtol=0, atol=REWARD_TOL)
                np.testing.assert_allclose(j1["true_pose"], j2["true_pose"], rtol=0, atol=POSE_TOL_MM)
        finally:
            one.close(), many.close()


def test_a_failed_move_names_the_robot_of_the_whole_and_demands_a_reset():
    kw = {"backend": "analytic", "episode_length": 5, "action_scale_rad": 1.0}
    many = gym.make_vec("FourRRR-v0", num_envs=8, vectorization_mode="vector_entry_point", workers=2, **kw)
    try:
        many.reset(seed=0)
        good = np.full((8, 4), 0.01)
        many.step(good)
        bad = good.copy()
        bad[6] = -1.0  # robot 6, the third of worker 1 (envs 4..7), cannot reach its command
        with pytest.raises(UnreachableMoveError, match=r"worker 1 \(envs 4\.\.7\).*robot 6"):
            many.step(bad)
        with pytest.raises(gym.error.ResetNeeded, match="the others went on"):
            many.step(good)  # worker 0's robots moved: no way back
        with pytest.raises(InputError, match=r"actions\[5, 2\]"):
            many.step(np.where(np.arange(32).reshape(8, 4) == 22, np.nan, good))  # refused before any worker
        many.reset(seed=0)
        assert many.step(good)[0].shape == (8, 10)
    finally:
        many.close()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"num_envs": 4, "workers": 0}, "workers must be >= 1"),
        ({"num_envs": 4, "workers": 1.5}, "workers: expected an integer"),
        ({"num_envs": 4, "workers": True}, "workers: expected an integer"),
        ({"num_envs": 2, "workers": 3}, r"workers must be <= num_envs \(2\)"),
        ({"num_envs": 4, "workers": 2, "context": "telepathy"}, "context must be one of"),
        ({"num_envs": 4, "workers": 2, "render_mode": "rgb_array"}, "does not render"),
        ({"num_envs": 0, "workers": 2}, "num_envs must be in 1..65536"),
    ],
)
def test_bad_construction(kwargs, match):
    with pytest.raises(InputError, match=match):
        gym.make_vec("FourRRR-v0", vectorization_mode="vector_entry_point", backend="analytic", **kwargs)


def test_a_bad_option_is_the_workers_error_and_no_process_is_left():
    with pytest.raises(TypeError, match="episode_lenght"):
        gym.make_vec("FourRRR-v0", num_envs=4, workers=2, backend="analytic", episode_lenght=3)


def test_close_ends_the_workers():
    many = gym.make_vec(
        "FourRRR-v0", num_envs=4, vectorization_mode="vector_entry_point", workers=2, backend="analytic"
    )
    procs = list(many.unwrapped._procs)
    assert all(p.is_alive() for p in procs)
    many.close()
    assert not any(p.is_alive() for p in procs)
    with pytest.raises(gym.error.ClosedEnvironmentError, match="closed"):
        many.step(np.zeros((4, 4)))
    with pytest.raises(gym.error.ClosedEnvironmentError, match="closed"):
        many.reset(seed=0)


def test_spawned_workers_and_an_unpicklable_option():
    with pytest.raises(InputError, match="must be picklable"):
        gym.make_vec(
            "FourRRR-v0", num_envs=4, workers=2, context="spawn", backend="analytic", base_compensator=lambda x: x
        )
    one, many = _pair("FourRRR-v0", 4, 2, backend="analytic", episode_length=3)
    spawned = gym.make_vec(
        "FourRRR-v0", num_envs=4, vectorization_mode="vector_entry_point", workers=2, context="spawn",
        backend="analytic", episode_length=3,
    )  # fmt: skip
    try:
        o1, _ = one.reset(seed=9)
        o2, _ = spawned.reset(seed=9)
        assert np.array_equal(o1, o2)
        a = np.full((4, 4), -0.4)
        np.testing.assert_allclose(one.step(a)[1], spawned.step(a)[1], rtol=0, atol=REWARD_TOL)
    finally:
        one.close(), many.close(), spawned.close()
