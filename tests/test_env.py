"""The Gymnasium env FourRRR-v0 (envs/fourrrr_env) and the robot-cell interface (fourrrr.measure.cell)."""

from __future__ import annotations

import functools
import math
import pickle
import subprocess
import sys
import textwrap
import warnings

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import fourrrr  # noqa: F401  (registers FourRRR-v0)
from fourrrr.compensation import GeometricCompensator
from fourrrr.measure import TRACKER_SIGMA_X_MM, TRACKER_SIGMA_Y_MM, LaserTracker
from fourrrr.measure.cell import RobotCell, SimulatedCell
from fourrrr.model.geometry import Geometry
from fourrrr.model.kinematics import chain_state, servo_jacobian
from fourrrr.model.nullspace import internal_force_direction
from fourrrr.rl.spaces import spaces_of
from fourrrr.robots.analytic import AnalyticRobot
from fourrrr.robots.presets import robot_spec
from fourrrr_env.env import FourRRREnv

BACKENDS = ("pymunk", "analytic")


def _run_python(code: str) -> str:
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return out.stdout


def _same(a, b) -> bool:
    """Exact equality of observations / infos (arrays elementwise, NaN equal to NaN)."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True)
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    return type(a) is type(b) and a == b


def _actions(n: int, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [rng.uniform(-1, 1, 4).astype(np.float32) for _ in range(n)]


# --- registration ---------------------------------------------------------------------------


def test_one_registration_for_both_ways_in():
    """fourrrr registers the env through fourrrr_env's entry point, by its entry-point string."""
    import importlib.metadata

    import gymnasium as gym

    import fourrrr_env

    (ep,) = importlib.metadata.entry_points(group=fourrrr.ENV_PLUGIN_GROUP, name="fourrrr_env")
    assert ep.load() is fourrrr_env.register_envs
    assert gym.spec(fourrrr_env.ENV_ID).entry_point == fourrrr_env.ENTRY_POINT == "fourrrr_env.env:FourRRREnv"


def test_registration_is_cheap_idempotent_and_works_both_ways():
    out = _run_python("""
        import sys, warnings
        warnings.simplefilter("error")
        import fourrrr, gymnasium as gym, fourrrr_env
        assert "FourRRR-v0" in gym.registry
        assert fourrrr_env.register_envs() and fourrrr_env.register_envs()   # again: no re-registration warning
        import importlib; importlib.reload(fourrrr_env)
        heavy = [m for m in ("torch", "stable_baselines3", "pymunk", "fourrrr_env.env") if m in sys.modules]
        assert not heavy, heavy
        env = gym.make("FourRRR-v0", backend="analytic")
        env.reset(seed=0)
        assert "torch" not in sys.modules and "stable_baselines3" not in sys.modules
        print("ok")
    """)
    assert out.strip() == "ok"
    out = _run_python("""
        import gymnasium as gym
        env = gym.make("fourrrr_env:FourRRR-v0", backend="analytic")
        obs, info = env.reset(seed=1)
        print(type(env.unwrapped).__name__, obs.shape)
    """)
    assert out.split() == ["FourRRREnv", "(10,)"]


# --- API checkers -----------------------------------------------------------------------------


def test_gymnasium_check_env_no_warnings():
    from gymnasium.utils.env_checker import check_env

    env = gym.make("FourRRR-v0", render_mode="rgb_array")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    assert [str(w.message) for w in caught] == []


def test_sb3_check_env_no_warnings():
    from stable_baselines3.common.env_checker import check_env

    env = gym.make("FourRRR-v0")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    assert [str(w.message) for w in caught] == []


def test_spaces_are_clean():
    env = FourRRREnv(backend="analytic")
    for space in (env.action_space, env.observation_space):
        assert space.dtype == np.float32
        assert np.all(space.low == -1) and np.all(space.high == 1)
    assert env.action_space.shape == (4,) and env.observation_space.shape == (10,)


# --- determinism and copies ---------------------------------------------------------------------


@pytest.mark.parametrize("backend", BACKENDS)
def test_same_seed_gives_identical_episodes(backend):
    envs = [gym.make("FourRRR-v0", backend=backend) for _ in range(2)]
    (o1, i1), (o2, i2) = (e.reset(seed=42) for e in envs)
    assert _same(o1, o2) and _same(i1, i2)
    steps = 0
    for a in _actions(50):
        r1 = envs[0].step(a)
        r2 = envs[1].step(a)
        assert _same(r1[0], r2[0]) and r1[1] == r2[1] and r1[2:4] == r2[2:4] and _same(r1[4], r2[4])
        assert math.isfinite(r1[1]) and math.isfinite(r1[4]["true_error_mm"])
        steps += 1
    assert steps == 50 and r1[3] is True  # truncated after episode_length = 50
    # A different seed is a different episode (so the equality above is not vacuous).
    o3, _ = envs[1].reset(seed=43)
    o1, _ = envs[0].reset(seed=42)
    assert not np.array_equal(o1, o3)


@pytest.mark.parametrize("backend", BACKENDS)
def test_pickled_env_continues_exactly(backend):
    env = gym.make("FourRRR-v0", backend=backend, episode_length=20)
    env.reset(seed=7)
    acts = _actions(30, seed=1)
    for a in acts[:6]:
        env.step(a)
    data = pickle.dumps(env)
    assert (
        b"pymunk.space" not in data and b"fourrrr.robots.pymunk_robot" not in data
    )  # the world is rebuilt, not pickled
    clone = pickle.loads(data)
    assert clone.unwrapped.np_random.bit_generator.state == env.unwrapped.np_random.bit_generator.state
    for a in acts[6:12]:
        r1, r2 = env.step(a), clone.step(a)
        assert _same(r1[0], r2[0]) and r1[1] == r2[1] and _same(r1[4], r2[4])
    for e in (env, clone):  # unseeded reset: the same np_random stream continues in both
        e.reset()
    for seed in (None, 11):
        o1, i1 = env.reset(seed=seed)
        o2, i2 = clone.reset(seed=seed)
        assert _same(o1, o2) and _same(i1, i2)
        for a in acts[12:16]:
            r1, r2 = env.step(a), clone.step(a)
            assert _same(r1[0], r2[0]) and r1[1] == r2[1] and _same(r1[4], r2[4])


def test_pickle_before_reset():
    env = FourRRREnv(backend="analytic")
    clone = pickle.loads(pickle.dumps(env))
    assert _same(env.reset(seed=3)[0], clone.reset(seed=3)[0])


def test_gymnasium_async_vector_env():
    envs = gym.make_vec("FourRRR-v0", num_envs=2, vectorization_mode="async")
    try:
        obs, info = envs.reset(seed=0)
        assert obs.shape == (2, 10) and obs.dtype == np.float32
        assert not np.array_equal(obs[0], obs[1])  # sub-envs get different seeds
        for _ in range(3):
            obs, rew, term, trunc, info = envs.step(envs.action_space.sample())
        assert obs.shape == (2, 10) and np.all(np.isfinite(rew)) and np.all(rew < 0)
        assert info["true_error_mm"].shape == (2,)
    finally:
        envs.close()


def test_sb3_subproc_vec_env():
    from stable_baselines3.common.vec_env import SubprocVecEnv

    make = functools.partial(gym.make, "fourrrr_env:FourRRR-v0")
    venv = SubprocVecEnv([make, make])
    try:
        venv.seed(0)
        obs = venv.reset()
        assert obs.shape == (2, 10)
        for _ in range(3):
            obs, rew, done, infos = venv.step(np.stack(_actions(2)))
        assert np.all(np.isfinite(rew)) and len(infos) == 2 and "servo_torques_Nm" in infos[0]
    finally:
        venv.close()


# --- bad actions ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.zeros(3, np.float32), r"shape \(4,\)"),
        (np.zeros((1, 4), np.float32), r"shape \(4,\)"),
        (np.array([0, 0, np.nan, 0], np.float32), r"action\[2\]"),
        (np.array([0, np.inf, 0, 0], np.float32), r"action\[1\]"),
        ("abcd", r"action"),
    ],
)
def test_bad_action_raises_and_moves_nothing(bad, match):
    env, twin = (FourRRREnv(backend="pymunk", episode_length=10) for _ in range(2))
    env.reset(seed=5)
    twin.reset(seed=5)
    a0, a1 = _actions(2, seed=2)
    env.step(a0)
    twin.step(a0)
    with pytest.raises(ValueError, match=match):
        env.step(bad)
    assert env._t == twin._t == 1
    r1, r2 = env.step(a1), twin.step(a1)
    assert _same(r1[0], r2[0]) and r1[1] == r2[1] and _same(r1[4], r2[4])


def test_out_of_box_action_is_clipped_and_episode_end():
    env, twin = (FourRRREnv(backend="analytic", episode_length=3) for _ in range(2))
    env.reset(seed=0)
    twin.reset(seed=0)
    i1 = env.step(np.array([5.0, -5.0, 0.5, 0.0]))[4]
    i2 = twin.step(np.array([1.0, -1.0, 0.5, 0.0], np.float32))[4]
    assert _same(i1, i2)
    np.testing.assert_allclose(i1["correction_rad"], [2e-3, -2e-3, 1e-3, 0.0])
    env.step(np.zeros(4, np.float32))
    assert env.step(np.zeros(4, np.float32))[3] is True
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.zeros(4, np.float32))
    with pytest.raises(gym.error.ResetNeeded):
        FourRRREnv(backend="analytic").step(np.zeros(4, np.float32))


# --- observation semantics --------------------------------------------------------------------


def test_observation_slots():
    env = FourRRREnv(backend="analytic", episode_length=5)
    obs, info = env.reset(seed=9)
    np.testing.assert_array_equal(obs[3:6], 0.0)  # previous target of step 1: home
    for _ in range(5):
        prev_obs = obs
        obs, _, _, _, info = env.step(np.zeros(4, np.float32))
        target = info["target_pose"]
        np.testing.assert_allclose(prev_obs[:2], target[:2] / 80.0, rtol=1e-6)  # float32
        np.testing.assert_allclose(prev_obs[6:], (info["base_cmd_rad"] - spaces_of().alpha_home_rad) / 0.6, atol=1e-7)
        np.testing.assert_array_equal(obs[3:6], prev_obs[0:3])  # where it came from
        assert np.all(np.abs(target[:2]) <= 60.0)


# --- physics -----------------------------------------------------------------------------------


@pytest.mark.parametrize("backend", BACKENDS)
def test_nominal_robot_error_is_tracker_noise_only(backend):
    env = FourRRREnv(preset="nominal", backend=backend, nongeometric=False, episode_length=30)
    env.reset(seed=1)
    sigma_phi = LaserTracker().sigma_phi_rad
    for _ in range(30):
        info = env.step(np.zeros(4, np.float32))[4]
        assert abs(info["measured_error_x_mm"]) < 5 * TRACKER_SIGMA_X_MM
        assert abs(info["measured_error_y_mm"]) < 5 * TRACKER_SIGMA_Y_MM
        assert abs(math.radians(info["measured_error_phi_deg"])) < 5 * sigma_phi
        assert info["true_error_mm"] < 1e-5 and abs(info["true_error_phi_deg"]) < 1e-6
        assert np.all(np.abs(info["servo_torques_Nm"]) < 1e-2)  # no geometric error: no preload


def test_true_geometry_compensator_beats_nominal_ik(tmp_path):
    true_geometry = robot_spec("paper").geometry
    comp = GeometricCompensator(true_geometry)
    comp.save(tmp_path / "true.json")
    results = {}
    for name, base in (("none", None), ("object", comp), ("file", str(tmp_path / "true.json"))):
        env = FourRRREnv(preset="paper", backend="pymunk", base_compensator=base, episode_length=30)
        env.reset(seed=4)
        infos = [env.step(np.zeros(4, np.float32))[4] for _ in range(30)]
        results[name] = infos
    err = {
        k: np.mean([i["true_error_mm"] + 112 * abs(math.radians(i["true_error_phi_deg"])) for i in v])
        for k, v in results.items()
    }
    assert err["object"] < 0.7 * err["none"], err  # measured: 0.19 vs 0.41 mm
    assert all(_same(a, b) for a, b in zip(results["object"], results["file"], strict=False))  # file == object


@pytest.mark.parametrize("backend", BACKENDS)
def test_preload_action_changes_torque_not_pose(backend):
    g = Geometry.nominal()
    envs = [FourRRREnv(backend=backend, nongeometric=False, tracker_noise=False) for _ in range(3)]
    for e in envs:
        e.reset(seed=5)
    target = envs[0]._targets[0]
    n = internal_force_direction(g, target)
    jac = servo_jacobian(g, chain_state(g, target[None]))[0]
    np.testing.assert_allclose(jac.T @ n, 0.0, atol=1e-12)  # n spans the null space of Jᵀ
    move_x = jac @ np.array([1.0, 0.0, 0.0])  # a correction that moves the platform along x
    acts = [np.zeros(4), n / np.abs(n).max(), move_x / np.abs(move_x).max()]
    zero, preload, move = (e.step(a.astype(np.float32))[4] for e, a in zip(envs, acts, strict=False))

    def delta(info):
        d = info["true_pose"] - zero["true_pose"]
        return math.hypot(d[0], d[1]) + 112 * abs(d[2]), float(
            np.linalg.norm(info["servo_torques_Nm"] - zero["servo_torques_Nm"])
        )

    dpose_p, dtau_p = delta(preload)
    dpose_m, dtau_m = delta(move)
    assert dtau_p > 10.0 and dpose_p < 2e-3  # N·m vs mm: ~17 N·m for < 1 µm
    assert dpose_m > 0.3 and dtau_m < 0.1  # the same-size positioning correction: ~0.45 mm, ~0.03 N·m
    assert dpose_p < 0.01 * dpose_m and dtau_p > 100 * dtau_m
    assert abs(preload["preload_torque_Nm"] - zero["preload_torque_Nm"]) > 0.99 * dtau_p


def test_preload_penalty():
    kw = dict(backend="analytic", nongeometric=False, tracker_noise=False)
    plain, penal = FourRRREnv(**kw), FourRRREnv(preload_penalty=0.5, **kw)
    plain.reset(seed=2)
    penal.reset(seed=2)
    a = np.array([0.3, -0.2, 0.1, 0.4], np.float32)
    _, r0, _, _, info = plain.step(a)
    _, r1, _, _, _ = penal.step(a)
    assert r1 == pytest.approx(r0 - 0.5 * abs(info["preload_torque_Nm"]), rel=1e-12)
    assert abs(info["preload_torque_Nm"]) > 0.1
    # In equilibrium without external load all servo torque is internal: Jᵀ τ ≈ 0.
    assert abs(info["preload_torque_Nm"]) == pytest.approx(np.linalg.norm(info["servo_torques_Nm"]), rel=1e-3)


def test_reward_is_weighted_measured_error():
    env = FourRRREnv(backend="analytic", reward_scale_mm=0.2)
    env.reset(seed=0)
    _, r, _, _, info = env.step(np.zeros(4, np.float32))
    weighted = info["measured_error_mm"] + 112.0 * abs(math.radians(info["measured_error_phi_deg"]))
    assert r == pytest.approx(-weighted / 0.2, rel=1e-12)
    assert abs(info["measured_error_mm"] - info["true_error_mm"]) < 0.01


def test_squared_reward_shape():
    lin = FourRRREnv(backend="analytic", reward_scale_mm=0.01)
    sq = FourRRREnv(backend="analytic", reward_scale_mm=0.01, reward_shape="squared")
    lin.reset(seed=3), sq.reset(seed=3)
    a = np.full(4, 0.3, np.float32)
    for _ in range(5):
        _, r_lin, _, _, i_lin = lin.step(a)
        _, r_sq, _, _, i_sq = sq.step(a)
        assert i_sq["weighted_error_mm"] == i_lin["weighted_error_mm"]  # same robot, same noise
        assert r_sq == pytest.approx(-(r_lin**2), rel=1e-12)


# --- pluggable robot cell -----------------------------------------------------------------------


class MeasurementOnlyCell:
    """What a real robot's driver offers: move and measure, no true pose, no torques."""

    def __init__(self):
        self._inner = SimulatedCell(
            AnalyticRobot(robot_spec("paper-no-backlash").geometry, robot_spec("paper-no-backlash").nongeometric)
        )

    def move(self, alpha_cmd):
        return self._inner.move(alpha_cmd)

    def reset(self, seed=None):
        self._inner.reset(seed)


def test_measurement_only_cell():
    cell = MeasurementOnlyCell()
    assert isinstance(cell, RobotCell) and isinstance(cell._inner, RobotCell)
    env = FourRRREnv(cell=cell, episode_length=5, render_mode="rgb_array")
    sim = FourRRREnv(backend="analytic", episode_length=5)
    (o1, _), (o2, _) = env.reset(seed=3), sim.reset(seed=3)
    assert np.array_equal(o1, o2)
    for a in _actions(5):
        _, r1, _, _, i1 = env.step(a)
        _, r2, _, _, i2 = sim.step(a)
        assert r1 == r2 and np.array_equal(i1["m1_mm"], i2["m1_mm"])
        assert math.isnan(i1["true_error_mm"]) and np.all(np.isnan(i1["servo_torques_Nm"]))
        assert math.isnan(i1["preload_torque_Nm"]) and np.all(np.isnan(i1["true_pose"]))
    assert env.render().shape == (400, 400, 3)  # drawn from the measured pose and the nominal geometry
    with pytest.raises(ValueError, match="servo torques"):
        FourRRREnv(cell=MeasurementOnlyCell(), preload_penalty=1.0).reset(seed=0)


def test_randomized_geometry():
    env = FourRRREnv(backend="analytic", randomize="geometry", episode_length=2)
    _, i1 = env.reset(seed=1)
    g1 = env.cell.geometry
    _, i2 = env.reset(seed=2)
    g2 = env.cell.geometry
    _, i3 = env.reset(seed=1)
    assert i1["robot_seed"] != i2["robot_seed"] and g1 != g2
    assert i3["robot_seed"] == i1["robot_seed"] and env.cell.geometry == g1
    assert g1 == robot_spec("paper", robot_seed=i1["robot_seed"]).geometry
    with pytest.raises(ValueError, match="tolerances"):
        FourRRREnv(preset="nominal", randomize="geometry")


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"backend": "mujoco"}, "backend"),
        ({"preset": "x"}, "preset"),
        ({"episode_length": 0}, "episode_length"),
        ({"action_scale_rad": -1.0}, "action_scale_rad"),
        ({"workspace_half_width_mm": 100.0}, "workspace"),
        ({"render_mode": "ansi"}, "render_mode"),
        ({"randomize": "all"}, "randomize"),
        ({"reward_shape": "cubic"}, "reward_shape"),
    ],
)
def test_bad_options(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FourRRREnv(**kwargs)


# --- rendering ---------------------------------------------------------------------------------


def test_rgb_array_render():
    env = gym.make("FourRRR-v0", render_mode="rgb_array", render_size_px=300)
    env.reset(seed=0)
    f0 = env.render()
    assert f0.dtype == np.uint8 and f0.shape == (300, 300, 3)
    assert f0.std() > 10.0
    env.step(np.zeros(4, np.float32))
    f1 = env.render()
    assert np.count_nonzero(np.any(f0 != f1, axis=-1)) > 100  # the mechanism moved
    # A larger error gain draws a longer error arrow: more pixels change.
    big = gym.make("FourRRR-v0", render_mode="rgb_array", render_size_px=300, render_error_gain=3000.0)
    big.reset(seed=0)
    big.step(np.zeros(4, np.float32))
    assert not np.array_equal(big.render(), f1)


def test_human_render_needs_a_display(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    with pytest.raises(RuntimeError, match="display"):
        FourRRREnv(render_mode="human")
    with pytest.raises(RuntimeError, match="display"):
        gym.make("FourRRR-v0", render_mode="human")  # not gymnasium's pygame fallback
    assert FourRRREnv(backend="analytic").metadata["render_modes"] == ["rgb_array"]


def test_human_render_draws_into_a_matplotlib_figure(monkeypatch):
    import matplotlib

    matplotlib.use("Agg")  # stands in for a window
    monkeypatch.setenv("DISPLAY", ":0")
    env = FourRRREnv(backend="analytic", render_mode="human", episode_length=2)
    assert "human" in env.metadata["render_modes"]
    monkeypatch.setattr("matplotlib.pyplot.pause", lambda interval: None)
    env.reset(seed=0)
    assert env.step(np.zeros(4, np.float32))[0].shape == (10,) and env.render() is None
    assert env._figure is not None
    env.close()
    env.close()
    assert env._figure is None


def test_internal_force_direction_matches_servo_jacobian():
    rng = np.random.default_rng(0)
    spec = robot_spec("paper", robot_seed=3)
    for g in (Geometry.nominal(), spec.geometry):
        for _ in range(20):
            pose = np.array([*rng.uniform(-80, 80, 2), math.radians(rng.uniform(-10, 10))])
            n = internal_force_direction(g, pose)
            jac = servo_jacobian(g, chain_state(g, pose[None]))[0]
            u = np.linalg.svd(jac)[0][:, 3]
            assert np.linalg.norm(n) == pytest.approx(1.0) and n[0] > 0
            np.testing.assert_allclose(np.abs(n @ u), 1.0, atol=1e-12)


def test_full_workspace_and_orientation_range_fit_the_observation_box():
    env = FourRRREnv(backend="analytic", workspace_half_width_mm=80.0, phi_half_range_deg=10.0, episode_length=40)
    obs, _ = env.reset(seed=8)
    seen = [obs]
    for _ in range(40):
        obs, _, _, _, info = env.step(np.zeros(4, np.float32))
        seen.append(obs)
    seen = np.array(seen)
    assert np.all(np.abs(seen[:, :6]) <= 1.0)  # targets at the box edge map to ±1 exactly
    assert np.all(np.abs(seen[:, 6:]) < 0.9)  # commands: at most 0.51 rad / 0.6 rad, far from the clip
    assert np.abs(seen[:, 2]).max() > 0.5  # orientation targets are drawn


def test_fixed_geometry_option():
    g = robot_spec("paper", robot_seed=9).geometry
    env = FourRRREnv(backend="analytic", geometry=g, episode_length=3)
    env.reset(seed=0)
    assert env.cell.geometry == g
    with pytest.raises(ValueError, match="geometry"):
        FourRRREnv(geometry=g, randomize="geometry")


@pytest.mark.parametrize("shape", ["linear", "squared", "quadratic"])
def test_reward_for_is_the_step_reward_and_previous_target_is_reported(shape):
    env = gym.make("FourRRR-v0", backend="analytic", reward_shape=shape, preload_penalty=0.5)
    _, info0 = env.reset(seed=4)
    np.testing.assert_array_equal(info0["previous_target_pose"], np.zeros(3))
    targets = []
    for k in range(5):
        _, r, _, _, info = env.step(np.full(4, 0.1 * k, dtype=np.float32))
        targets.append(info["target_pose"])
        expected_prev = np.zeros(3) if k == 0 else targets[k - 1]
        np.testing.assert_array_equal(info["previous_target_pose"], expected_prev)
        # exactly the formula step used
        assert env.unwrapped.reward_for(info["measured_pose"], info["target_pose"], info) == r
        # vectorised over targets: a measured pose on the target scores only the preload penalty
        g = np.stack([info["measured_pose"], info["target_pose"]])
        rs = env.unwrapped.reward_for(info["measured_pose"], g, info)
        assert rs.shape == (2,)
        assert rs[0] == pytest.approx(-0.5 * abs(info["preload_torque_Nm"]), abs=1e-12) and rs[1] == r
    with pytest.raises(ValueError, match="preload_torque_Nm"):
        env.unwrapped.reward_for(info["measured_pose"], info["target_pose"])


@settings(max_examples=60, deadline=None)
@given(
    err=st.tuples(*[st.floats(-0.1, 0.1)] * 2, st.floats(-1e-3, 1e-3)),
    phi0=st.floats(-0.05, 0.05),
    scale=st.floats(0.001, 0.2),
)
def test_reward_is_a_norm_of_reward_error(err, phi0, scale):
    """reward_error is the weighted error the reward of each shape is a norm of, in reward units."""
    target = np.array([1.0, -2.0, phi0])
    measured = target + np.array(err)
    shapes = {}
    for shape in ("linear", "squared", "quadratic"):
        env = FourRRREnv(backend="analytic", reward_shape=shape, reward_scale_mm=scale)
        e = env.reward_error(measured, target)
        np.testing.assert_allclose(e, np.array(err) * [1.0, 1.0, 112.0] / scale, rtol=1e-9, atol=1e-9)
        shapes[shape] = float(env.reward_for(measured, target))
    lin = np.hypot(e[0], e[1]) + abs(e[2])
    assert shapes["linear"] == pytest.approx(-lin, rel=1e-12, abs=1e-12)
    assert shapes["squared"] == pytest.approx(-lin * lin, rel=1e-12, abs=1e-12)
    assert shapes["quadratic"] == pytest.approx(-float(e @ e), rel=1e-12, abs=1e-12)
