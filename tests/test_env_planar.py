"""``PlanarRRR-v0`` (envs/fourrrr_env/planar.py): the env of any planar n-RRR, on the shipped 3RRR and
asymmetric 4RRR; with the paper's robot it is ``FourRRR-v0`` bit for bit."""

from __future__ import annotations

import math
import pickle
import subprocess
import sys
import textwrap
import warnings

import gymnasium as gym
import numpy as np
import pytest

import fourrrr  # noqa: F401  registers the envs
from fourrrr.compensation import GeometricCompensator
from fourrrr.errors import InputError
from fourrrr.measure import TRACKER_SIGMA_X_MM, TRACKER_SIGMA_Y_MM, LaserTracker
from fourrrr.model.description import ROBOT_FILES, load_robot
from fourrrr.model.geometry import Geometry
from fourrrr.model.kinematics import inverse
from fourrrr.rl.spaces import ALPHA_OBS_SCALE_RAD, spaces_of
from fourrrr_env.planar import PlanarRRREnv

BACKENDS = ("pymunk", "analytic")
EXAMPLES = ("3rrr-120", "4rrr-asym")  # the shipped robots other than the paper's
SETTLE_TOLERANCE_MM = 1e-4  # pymunk's settled pose equals the analytic one to 0.1 µm (issue 14) [mm]


def _same(a, b) -> bool:
    """Exact equality of observations / infos (arrays elementwise, NaN equal to NaN)."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True)
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    return type(a) is type(b) and a == b


def _actions(count: int, n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.uniform(-1, 1, n).astype(np.float32) for _ in range(count)]


def _one_line(exc: BaseException) -> str:
    text = str(exc)
    assert text.strip() and "\n" not in text.strip(), text
    return text


# --- registration ------------------------------------------------------------------------------


def test_importing_fourrrr_registers_both_envs_cheaply():
    import fourrrr_env

    assert (
        gym.spec("PlanarRRR-v0").entry_point == fourrrr_env.PLANAR_ENV_ENTRY_POINT == "fourrrr_env.planar:PlanarRRREnv"
    )
    assert gym.spec("FourRRR-v0").entry_point == "fourrrr_env.env:FourRRREnv"
    code = """
        import sys, warnings
        warnings.simplefilter("error")
        import fourrrr, gymnasium as gym
        assert "PlanarRRR-v0" in gym.registry and "FourRRR-v0" in gym.registry
        assert fourrrr.register_env()   # again: no re-registration warning
        heavy = [m for m in ("torch", "stable_baselines3", "pymunk", "fourrrr_env.planar") if m in sys.modules]
        assert not heavy, heavy
        env = gym.make("PlanarRRR-v0", robot="3rrr-120", backend="analytic")
        print(type(env.unwrapped).__name__, env.reset(seed=0)[0].shape)
    """
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["PlanarRRREnv", "(9,)"]


# --- API checkers and spaces -------------------------------------------------------------------


@pytest.mark.parametrize("robot", EXAMPLES)
def test_gymnasium_check_env_no_warnings(robot):
    from gymnasium.utils.env_checker import check_env

    env = gym.make("PlanarRRR-v0", robot=robot, render_mode="rgb_array")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []


@pytest.mark.parametrize("robot", EXAMPLES)
def test_sb3_check_env_no_warnings(robot):
    from stable_baselines3.common.env_checker import check_env

    env = gym.make("PlanarRRR-v0", robot=robot)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    assert [str(w.message) for w in caught] == []


@pytest.mark.parametrize("robot", sorted(ROBOT_FILES))
def test_observation_and_action_sizes_are_6_plus_n_and_n(robot):
    n = load_robot(robot).n_chains
    env = PlanarRRREnv(robot=robot, backend="analytic", episode_length=3)
    assert env.observation_space.shape == (6 + n,) and env.action_space.shape == (n,)
    for space in (env.action_space, env.observation_space):
        assert space.dtype == np.float32 and np.all(space.low == -1) and np.all(space.high == 1)
    obs, info = env.reset(seed=0)
    assert obs.shape == (6 + n,) and info["alpha_cmd_rad"].shape == (n,) and info["servo_torques_Nm"].shape == (n,)
    assert len(env.unwrapped.spaces.obs_names) == 6 + n


def test_the_robot_can_be_a_path_or_a_description(tmp_path):
    from fourrrr.model.description import robot_text

    desc = load_robot("3rrr-120")
    path = tmp_path / "mine.toml"
    path.write_text(robot_text(desc))
    envs = [PlanarRRREnv(robot=r, backend="analytic", episode_length=5) for r in (desc, str(path), path, "3rrr-120")]
    first = [e.reset(seed=2)[0] for e in envs]
    assert all(np.array_equal(first[0], o) for o in first)


# --- the paper's robot: FourRRR-v0 ---------------------------------------------------------------


@pytest.mark.parametrize("backend", BACKENDS)
def test_planar_env_of_the_paper_robot_is_fourrrr_v0_bit_for_bit(backend):
    kw = dict(backend=backend, phi_half_range_deg=5.0, episode_length=20)
    envs = [gym.make("FourRRR-v0", **kw), gym.make("PlanarRRR-v0", robot="paper-4rrr", **kw)]
    (o1, i1), (o2, i2) = (e.reset(seed=5) for e in envs)
    assert _same(o1, o2) and _same(i1, i2)
    for a in _actions(20, 4, seed=3):
        r1, r2 = envs[0].step(a), envs[1].step(a)
        assert _same(r1[0], r2[0]) and r1[1] == r2[1] and _same(r1[4], r2[4])


# --- determinism and copies: the 3RRR --------------------------------------------------------------


@pytest.mark.parametrize("backend", BACKENDS)
def test_same_seed_gives_identical_3rrr_episodes(backend):
    envs = [gym.make("PlanarRRR-v0", robot="3rrr-120", backend=backend) for _ in range(2)]
    (o1, i1), (o2, i2) = (e.reset(seed=42) for e in envs)
    assert _same(o1, o2) and _same(i1, i2)
    for a in _actions(50, 3):
        r1, r2 = envs[0].step(a), envs[1].step(a)
        assert _same(r1[0], r2[0]) and r1[1] == r2[1] and r1[2:4] == r2[2:4] and _same(r1[4], r2[4])
        assert math.isfinite(r1[1]) and math.isfinite(r1[4]["true_error_mm"])
    assert r1[3] is True  # truncated after the 50 steps
    o3, _ = envs[1].reset(seed=43)
    assert not np.array_equal(envs[0].reset(seed=42)[0], o3)  # another seed, another episode


@pytest.mark.parametrize("robot", EXAMPLES)
def test_pickled_env_continues_exactly(robot):
    env = gym.make("PlanarRRR-v0", robot=robot, episode_length=12)
    n = env.action_space.shape[0]
    env.reset(seed=7)
    acts = _actions(12, n, seed=1)
    for a in acts[:5]:
        env.step(a)
    clone = pickle.loads(pickle.dumps(env))
    assert clone.unwrapped.robot == env.unwrapped.robot
    for a in acts[5:]:
        r1, r2 = env.step(a), clone.step(a)
        assert _same(r1[0], r2[0]) and r1[1] == r2[1] and _same(r1[4], r2[4])


# --- what the slots and the reward hold ---------------------------------------------------------------


@pytest.mark.parametrize("robot", EXAMPLES)
def test_observation_slots_are_the_robots(robot):
    desc = load_robot(robot)
    n, ws = desc.n_chains, desc.workspace
    env = PlanarRRREnv(robot=robot, backend="analytic", episode_length=5)
    assert env.workspace_half_width_mm == ws.calibration_half_width_mm  # default: its calibration square
    obs, _ = env.reset(seed=9)
    np.testing.assert_array_equal(obs[3:6], 0.0)  # previous target of step 1: home
    for _ in range(5):
        prev_obs = obs
        obs, _, _, _, info = env.step(np.zeros(n, np.float32))
        target = info["target_pose"]
        np.testing.assert_allclose(prev_obs[:2], target[:2] / ws.half_width_mm, rtol=1e-6)  # float32
        # the command slots are centred on the robot's own home angles (nominal IK of home)
        home = inverse(Geometry.nominal(desc), np.zeros(3))
        np.testing.assert_allclose(prev_obs[6:], (info["base_cmd_rad"] - home) / ALPHA_OBS_SCALE_RAD, atol=1e-6)
        np.testing.assert_array_equal(obs[3:6], prev_obs[0:3])
        assert np.all(np.abs(target[:2]) <= ws.calibration_half_width_mm)


@pytest.mark.parametrize("robot", EXAMPLES)
def test_orientation_weight_is_the_mean_platform_radius(robot):
    desc = load_robot(robot)
    env = PlanarRRREnv(robot=robot, backend="analytic", reward_scale_mm=0.5)
    dphi = 1e-4  # [rad]
    e = env.reward_error(np.array([0.0, 0.0, dphi]), np.zeros(3))
    wrap_rtol = 4 * np.finfo(float).eps * math.pi / dphi  # phi is wrapped about pi: a few ulp of pi
    np.testing.assert_allclose(e, [0.0, 0.0, float(np.mean(desc.radius)) * dphi / 0.5], rtol=wrap_rtol)
    assert spaces_of(desc).orientation_weight_mm_per_rad == pytest.approx(float(np.mean(desc.radius)), rel=1e-12)


@pytest.mark.parametrize("robot", EXAMPLES)
@pytest.mark.parametrize("backend", BACKENDS)
def test_nominal_robot_error_is_tracker_noise_only(robot, backend):
    n = load_robot(robot).n_chains
    env = PlanarRRREnv(robot=robot, preset="nominal", backend=backend, nongeometric=False, episode_length=20)
    env.reset(seed=1)
    sigma_phi = LaserTracker().sigma_phi_rad
    for _ in range(20):
        info = env.step(np.zeros(n, np.float32))[4]
        assert abs(info["measured_error_x_mm"]) < 5 * TRACKER_SIGMA_X_MM
        assert abs(info["measured_error_y_mm"]) < 5 * TRACKER_SIGMA_Y_MM
        assert abs(math.radians(info["measured_error_phi_deg"])) < 5 * sigma_phi
        assert info["true_error_mm"] < SETTLE_TOLERANCE_MM
        assert abs(math.radians(info["true_error_phi_deg"])) * 112.0 < SETTLE_TOLERANCE_MM
        if n == 3:
            assert info["preload_torque_Nm"] == 0.0  # a 3RRR has no internal force


def test_a_3rrr_reward_and_the_geometric_base_on_its_true_geometry(tmp_path):
    """The true geometry's inverse kinematics as the base removes most of the 3RRR's error."""
    from fourrrr.robots.presets import robot_spec

    desc = load_robot("3rrr-120")
    comp = GeometricCompensator(robot_spec("paper", robot=desc).geometry)
    comp.save(tmp_path / "true.json")
    err = {}
    for name, base in (("none", None), ("object", comp), ("file", str(tmp_path / "true.json"))):
        env = PlanarRRREnv(robot=desc, backend="analytic", base_compensator=base, episode_length=20)
        env.reset(seed=4)
        infos = [env.step(np.zeros(3, np.float32))[4] for _ in range(20)]
        err[name] = np.mean([i["weighted_error_mm"] for i in infos])
    assert err["object"] < 0.7 * err["none"], err
    assert err["object"] == err["file"]


# --- refusals -------------------------------------------------------------------------------------------


def test_a_wrongly_sized_action_is_refused_naming_the_shape():
    env = PlanarRRREnv(robot="3rrr-120", backend="analytic")
    env.reset(seed=0)
    with pytest.raises(InputError, match=r"expected shape \(3,\), got shape \(4,\)"):
        env.step(np.zeros(4, np.float32))
    with pytest.raises(InputError, match=r"action\[2\]"):
        env.step(np.array([0.0, 0.0, np.nan]))
    assert env.unwrapped._t == 0


def test_a_model_or_geometry_of_another_robot_is_refused_in_one_line(tmp_path):
    paper = GeometricCompensator(Geometry.nominal())
    paper.save(tmp_path / "paper.json")
    for base in (paper, str(tmp_path / "paper.json")):
        with pytest.raises(ValueError) as exc:
            PlanarRRREnv(robot="3rrr-120", backend="analytic", base_compensator=base)
        assert "paper-4rrr" in _one_line(exc.value) and "3rrr-120" in str(exc.value)
    with pytest.raises(InputError) as exc:
        PlanarRRREnv(robot="3rrr-120", backend="analytic", geometry=Geometry.nominal())
    assert "paper-4rrr" in _one_line(exc.value)


def test_the_target_square_stays_in_the_robots_workspace():
    ws = load_robot("3rrr-120").workspace
    with pytest.raises(InputError, match=f"workspace_half_width_mm must be in \\(0, {ws.half_width_mm:g}\\]"):
        PlanarRRREnv(robot="3rrr-120", backend="analytic", workspace_half_width_mm=ws.half_width_mm + 1)
    with pytest.raises(InputError, match="phi_half_range_deg"):
        PlanarRRREnv(robot="3rrr-120", backend="analytic", phi_half_range_deg=ws.phi_half_range_deg + 1)


def test_a_bad_robot_file_is_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n')
    with pytest.raises(InputError) as exc:
        PlanarRRREnv(robot=bad)
    _one_line(exc.value)


def test_rgb_array_render_of_a_3rrr():
    env = gym.make("PlanarRRR-v0", robot="3rrr-120", render_mode="rgb_array", render_size_px=200)
    env.reset(seed=0)
    f0 = env.render()
    assert f0.dtype == np.uint8 and f0.shape == (200, 200, 3) and f0.std() > 10.0
    env.step(np.zeros(3, np.float32))
    assert np.count_nonzero(np.any(env.render() != f0, axis=-1)) > 50  # the mechanism moved
