"""The vector env (issue 26): ``gym.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point")``
equals N single envs (``SyncVectorEnv`` of ``gym.make``) given the same seeds and actions.

What "equal" means (the class doc): observations, flags, the infos' integers and every random draw
are identical; poses, rewards and the infos' floats agree to the equilibrium solver's tolerance,
``FORWARD_TOL_MM`` = 1e-9 mm (the batched solve takes another floating-point path). The tolerances
below follow from it: a pose within 1e-9 mm, a reward (error / 0.1 mm) within 1e-8, a servo torque
(5,000 N·m/rad times an angle within ~1e-11 rad) within 1e-6 N·m.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from vector_infos import POSE_TOL_MM, REWARD_TOL, same_infos

import fourrrr  # noqa: F401
from fourrrr.errors import InputError, UnreachableMoveError
from fourrrr.model import Geometry, inverse
from fourrrr.model.description import load_robot
from fourrrr.model.nullspace import internal_force_bases, internal_force_basis
from fourrrr.robots.analytic import TORQUE_TO_NM
from fourrrr.robots.analytic_batch import AnalyticBatch
from fourrrr.robots.presets import make_robot
from fourrrr_env.vector import FourRRRVectorEnv, PlanarRRRVectorEnv
from fourrrr_env.vector_args import AutoresetMode

# gymnasium 1.0 (the floor) has next-step autoreset only: its SyncVectorEnv takes no autoreset_mode
# and no reset_mask, so the other modes are compared with it from 1.1 on.
SYNC_MODES = hasattr(gym.vector, "AutoresetMode")
needs_sync_modes = pytest.mark.skipif(not SYNC_MODES, reason="gymnasium < 1.1: SyncVectorEnv has one autoreset mode")


def _pair(env_id: str, n: int, mode: AutoresetMode = AutoresetMode.NEXT_STEP, **kw):
    vec = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", autoreset_mode=mode, **kw)
    vector_kwargs = {"autoreset_mode": mode} if SYNC_MODES else {}
    sync = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync", vector_kwargs=vector_kwargs, **kw)
    return vec, sync


def _run_equal(vec, sync, steps: int, seed: int = 7) -> int:
    """Step both with the same random actions; assert equality; the number of resets seen."""
    (ov, iv), (os_, is_) = vec.reset(seed=seed), sync.reset(seed=seed)
    assert np.array_equal(ov, os_)
    same_infos(iv, is_, "reset")
    rng = np.random.default_rng(seed)
    resets = 0
    for t in range(steps):
        a = rng.uniform(-1.2, 1.2, vec.action_space.shape)  # some clipped
        (o1, r1, te1, tr1, i1), (o2, r2, te2, tr2, i2) = vec.step(a), sync.step(a)
        assert np.array_equal(o1, o2), f"step {t}: observations differ"
        assert np.array_equal(te1, te2) and np.array_equal(tr1, tr2), f"step {t}: flags differ"
        np.testing.assert_allclose(r1, r2, rtol=0, atol=REWARD_TOL, err_msg=f"step {t}: rewards")
        same_infos(i1, i2, f"step {t}")
        resets += int(np.sum(i1["step"] == 0))
    return resets


def test_batched_equals_single_envs_across_autoresets():
    vec, sync = _pair("FourRRR-v0", 6, backend="analytic", episode_length=4, phi_half_range_deg=5.0)
    assert isinstance(vec.unwrapped, FourRRRVectorEnv) and vec.unwrapped.batched
    assert _run_equal(vec, sync, 14) == 6 * 2  # two autoresets of every row (NEXT_STEP)


def test_backlash_task_batched_equals_single_envs():
    """The dead band's joint directions are batched state too (issue 27's backlash, issue 26's task)."""
    vec, sync = _pair("FourRRR-Backlash-v0", 5, backend="analytic", episode_length=4, randomize="geometry")
    assert vec.unwrapped.batched and vec.unwrapped.envs[0].preset == "paper"
    _run_equal(vec, sync, 10)


@needs_sync_modes
def test_randomised_robots_and_same_step_autoreset():
    vec, sync = _pair(
        "FourRRR-v0", 4, AutoresetMode.SAME_STEP, backend="analytic", episode_length=3, randomize="geometry"
    )
    _run_equal(vec, sync, 8)
    _, info = vec.reset(seed=1)
    assert len(set(info["robot_seed"].tolist())) == 4  # four different robots, each seeded as its gym.make env


@pytest.mark.parametrize("robot", ["3rrr-120", "4rrr-asym"])
def test_planar_robots(robot):
    vec, sync = _pair("PlanarRRR-v0", 4, robot=robot, backend="analytic", episode_length=3, preload_penalty=0.05)
    assert isinstance(vec.unwrapped, PlanarRRRVectorEnv) and vec.unwrapped.batched
    _run_equal(vec, sync, 7)


def test_pymunk_is_looped_and_identical():
    vec, sync = _pair("FourRRR-v0", 2, episode_length=2)  # the default backend, as gym.make's
    assert not vec.unwrapped.batched
    _run_equal(vec, sync, 3)


def test_registry_and_spaces():
    vec = gym.make_vec("FourRRR-v0", num_envs=5, backend="analytic")  # the vector entry point is the default
    assert isinstance(vec, FourRRRVectorEnv)
    assert vec.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP and vec.batched
    assert vec.observation_space.shape == (5, 10) and vec.action_space.shape == (5, 4)
    obs, _ = vec.reset(seed=0)
    assert vec.observation_space.contains(obs)


@needs_sync_modes
def test_reset_mask_and_seed_list():
    vec, sync = _pair("FourRRR-v0", 4, AutoresetMode.DISABLED, backend="analytic", episode_length=2)
    seeds = [5, None, 9, 11]
    (ov, _), (os_, _) = vec.reset(seed=seeds), sync.reset(seed=seeds)
    assert np.array_equal(ov[[0, 2, 3]], os_[[0, 2, 3]])
    vec.reset(seed=3)
    sync.reset(seed=3)
    a = np.zeros((4, 4))
    for _ in range(2):
        vec.step(a), sync.step(a)
    with pytest.raises(gym.error.ResetNeeded, match="env 0"):
        vec.step(a)
    mask = np.array([True, False, True, False])
    (ov, iv), (os_, is_) = vec.reset(options={"reset_mask": mask}), sync.reset(options={"reset_mask": mask})
    same_infos(iv, is_, "masked reset")
    assert np.array_equal(ov[mask], os_[mask])
    assert iv["_step"].tolist() == mask.tolist()


@pytest.mark.parametrize(
    ("action", "match"),
    [
        (np.full((3, 4), np.nan), r"actions\[0, 0\] \(env 0, correction of servo 1\) is nan"),
        (np.zeros((3, 3)), r"expected shape \(3, 4\)"),
        (np.zeros((3, 4), complex), "complex"),
        ("left", "numbers of shape"),
    ],
)
def test_bad_actions_are_refused_before_any_move(action, match):
    vec = gym.make_vec("FourRRR-v0", num_envs=3, backend="analytic", episode_length=3)
    twin = gym.make_vec("FourRRR-v0", num_envs=3, backend="analytic", episode_length=3)
    vec.reset(seed=2), twin.reset(seed=2)
    with pytest.raises(InputError, match=match):
        vec.step(action)
    a = np.full((3, 4), 0.3)
    assert np.array_equal(vec.step(a)[0], twin.step(a)[0])


def test_unreachable_move_leaves_every_robot_as_before():
    kw = {"backend": "analytic", "episode_length": 5, "action_scale_rad": 1.0}
    vec = gym.make_vec("FourRRR-v0", num_envs=4, **kw)
    twin = gym.make_vec("FourRRR-v0", num_envs=4, **kw)
    vec.reset(seed=0), twin.reset(seed=0)
    good = np.full((4, 4), 0.01)
    vec.step(good), twin.step(good)
    bad = good.copy()
    bad[2] = -1.0  # robot 2 cannot reach its command
    with pytest.raises(UnreachableMoveError, match="robot 2"):
        vec.step(bad)
    for _ in range(3):  # the failed step never happened: the noise streams were given back
        (o1, r1, *_, i1), (o2, r2, *_, i2) = vec.step(good), twin.step(good)
        assert np.array_equal(o1, o2) and np.array_equal(r1, r2)
        assert np.array_equal(i1["true_pose"], i2["true_pose"]) and np.array_equal(i1["m1_mm"], i2["m1_mm"])


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"num_envs": 0}, "num_envs must be in 1..65536"),
        ({"num_envs": 2.5}, "num_envs: expected an integer"),
        ({"num_envs": 2, "autoreset_mode": "later"}, "autoreset_mode must be one of"),
        ({"num_envs": 2, "render_mode": "rgb_array"}, "does not render"),
        ({"num_envs": 2, "max_episode_steps": 0}, "max_episode_steps must be >= 1"),
        ({"num_envs": 2, "episode_lenght": 3}, "FourRRR-v0 has no option 'episode_lenght'"),
    ],
)
def test_bad_construction(kwargs, match):
    with pytest.raises((InputError, TypeError), match=match):
        FourRRRVectorEnv(**kwargs)


def test_three_rrr_task_with_large_corrections():
    """The 3RRR's assembly is tracked from its previous pose: with corrections ten times the default
    (0.02 rad) every row still lands where its gym.make env lands."""
    vec, sync = _pair("ThreeRRR-v0", 8, backend="analytic", episode_length=6, action_scale_rad=0.02)
    _run_equal(vec, sync, 13)


def test_an_autoresetting_rows_action_is_not_read():
    """NEXT_STEP: the step after a truncation resets that row and ignores its action, as SyncVectorEnv
    does: a NaN there is no error."""
    vec, sync = _pair("FourRRR-v0", 4, backend="analytic", episode_length=1)
    vec.reset(seed=0), sync.reset(seed=0)
    a = np.zeros((4, 4))
    vec.step(a), sync.step(a)  # every row truncates
    a[0, 0] = np.nan
    (o1, *_), (o2, *_) = vec.step(a), sync.step(a)
    assert np.array_equal(o1, o2)
    with pytest.raises(InputError, match=r"actions\[0, 0\]"):
        vec.step(a)  # now row 0 steps: its action is read


def test_max_episode_steps_minus_one_is_no_limit():
    vec = gym.make_vec("FourRRR-Backlash-v0", num_envs=4, backend="analytic", episode_length=60, max_episode_steps=-1)
    assert vec.unwrapped.limit == 60


def test_max_episode_steps_truncates_earlier():
    vec = FourRRRVectorEnv(num_envs=4, backend="analytic", episode_length=10, max_episode_steps=3)
    vec.reset(seed=0)
    flags = [bool(vec.step(np.zeros((4, 4)))[3].all()) for _ in range(3)]
    assert flags == [False, False, True]


# --- the batched robots against one robot each ----------------------------------------------------


@settings(max_examples=25, deadline=None)
@given(
    robot_seed=st.integers(0, 10_000),
    cmd_seed=st.integers(0, 2**32 - 1),
    robot=st.sampled_from(["paper-4rrr", "3rrr-120"]),
    preset=st.sampled_from(["paper-no-backlash", "paper"]),
)
def test_batch_move_is_each_robots_move(robot_seed, cmd_seed, robot, preset):
    """A batch of three robots of one kind, three moves: each row's pose is its robot's ``move``
    within the solver tolerance (with a dead band: by its joints' directions too), and each robot's
    noise stream is left where its own moves leave it."""
    desc = load_robot(robot)
    kind = {"backend": "analytic", "robot": desc}
    robots = [make_robot(preset, seed=robot_seed + k, robot_seed=robot_seed + k, **kind) for k in range(3)]
    twins = [make_robot(preset, seed=robot_seed + k, robot_seed=robot_seed + k, **kind) for k in range(3)]
    batch = AnalyticBatch(desc, 3)
    for i, r in enumerate(robots):
        batch.load(i, r)
    rng = np.random.default_rng(cmd_seed)
    nominal = Geometry.nominal(desc)
    for _ in range(3):
        targets = np.column_stack([rng.uniform(-60, 60, (3, 2)), rng.uniform(-0.1, 0.1, 3)])
        cmds = inverse(nominal, targets) + rng.uniform(-2e-3, 2e-3, (3, desc.n_chains))
        poses = batch.move(np.arange(3), cmds, guess=targets)
        for i, twin in enumerate(twins):
            np.testing.assert_allclose(poses[i], twin.move(cmds[i]), rtol=0, atol=POSE_TOL_MM)
            np.testing.assert_allclose(batch.torque[i] * TORQUE_TO_NM, twin.servo_torques_Nm, rtol=0, atol=1e-6)
    for r, twin in zip(robots, twins, strict=True):
        assert r._rng.random() == twin._rng.random()


@settings(max_examples=30, deadline=None)
@given(
    x=st.floats(-60, 60),
    y=st.floats(-60, 60),
    phi=st.floats(-0.15, 0.15),
    robot=st.sampled_from(["paper-4rrr", "3rrr-120"]),
)
def test_batched_null_space_is_the_scalar_one(x, y, phi, robot):
    g = Geometry.nominal(load_robot(robot))
    pose = np.array([x, y, phi])
    np.testing.assert_allclose(internal_force_bases(g, pose[None])[0], internal_force_basis(g, pose), atol=1e-12)
