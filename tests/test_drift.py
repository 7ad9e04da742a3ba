"""The drift task (issue 26, item 2): a robot that expands with the hall's temperature
(``fourrrr.robots.thermal``), the env options ``drift`` and ``observe_error`` behind
``FourRRR-Drift-v0``, the oracle-tracking floor, and the compensators that read the last measurement."""

from __future__ import annotations

import math
import pickle

import gymnasium as gym
import numpy as np
import pytest

import fourrrr  # noqa: F401  (registers the envs)
from fourrrr.errors import InputError
from fourrrr.model import Geometry
from fourrrr.model.forward import forward
from fourrrr.model.kinematics import inverse
from fourrrr.rl.evaluation import evaluate_approaches, oracle_floor, rms_stats, target_only_floor
from fourrrr.rl.policy import RLCompensator
from fourrrr.rl.spaces import OBSERVED_ERROR_SCALE_MM
from fourrrr.robots.thermal import (
    ALPHA_BASE_PER_K,
    AMBIENT_CORRELATION_S,
    AMBIENT_SIGMA_K,
    TIME_CONSTANT_S,
    ThermalDrift,
)

DRIFT = "FourRRR-Drift-v0"


def test_the_linear_shift_is_the_expanded_robots_own_equilibrium():
    """The shift ``Je_W δd`` is what the servo-compliant equilibrium of the expanded geometry gives for the
    same joint angles, to second order in αΔT (~1e-4 of the shift), at a pose far from the centre."""
    g = Geometry.from_errors(np.random.default_rng(3).normal(0, 0.02, 28))
    drift = ThermalDrift(0)
    drift.temperature_K = 2.0
    for pose in ([40.0, -25.0, 0.0], [-55.0, 50.0, 0.05], [0.0, 0.0, 0.0]):
        alpha = inverse(g, np.array(pose))
        at = forward(g, alpha)
        expanded = forward(g.with_errors(g.errors + drift.expansion(g)), alpha, initial=at)
        exact, linear = expanded - at, drift.pose_shift(g, at)
        assert np.hypot(*exact[:2]) > 0.01  # 2 K moves the platform ~20 µm: a real drift
        assert np.hypot(*(linear - exact)[:2]) < 1e-3 * np.hypot(*exact[:2]) + 1e-6


def test_the_base_plate_grows_away_from_its_dowel():
    """At chain 1's bearing the plate does not move; every other base joint moves by α_base ΔT along its
    line from there (the paper's base diagonal, 800 mm: 18.5 µm per kelvin)."""
    g = Geometry.nominal()
    d = ThermalDrift.expansion_per_K(g).reshape(4, 7)
    assert d[0, 4] == 0.0 and d[0, 5] == 0.0
    far = np.hypot(d[2, 4], d[2, 5])
    assert far == pytest.approx(ALPHA_BASE_PER_K * np.hypot(*(g.base[2] - g.base[0])), rel=1e-12)
    assert 0.018 < far < 0.019


def test_the_temperature_wanders_with_the_stationary_spread_of_its_model():
    """A first-order lag of an Ornstein-Uhlenbeck air: Var T = σ² τ_c / (τ_c + τ); over 200,000 moves (140
    correlation times) the sample std is within 20 % (its standard error ~6 %)."""
    d = ThermalDrift(11)
    temps = np.empty(200_000)
    for k in range(temps.size):
        d.advance()
        temps[k] = d.temperature_K
    want = AMBIENT_SIGMA_K * math.sqrt(AMBIENT_CORRELATION_S / (AMBIENT_CORRELATION_S + TIME_CONSTANT_S))
    assert abs(temps.std() / want - 1.0) < 0.2
    assert np.std(np.diff(temps)) < 0.01  # 10 s per move: a slow drift, not noise


def test_a_seeded_reset_starts_a_new_history_an_unseeded_one_goes_on():
    env = gym.make(DRIFT, backend="analytic")
    env.reset(seed=4)
    thermal = env.unwrapped._thermal
    start = thermal.state()
    for _ in range(5):
        env.step(np.zeros(4, np.float32))
    moved = thermal.moves
    env.reset()  # the hall goes on: time has passed for the robot
    assert thermal.moves == moved + 1 and thermal.state()[1:] != start[1:]  # + the home move
    env.reset(seed=4)
    assert thermal.state()[1:] == start[1:]


def test_drift_env_passes_both_checkers_and_two_seeded_instances_agree():
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(DRIFT, backend="analytic")
    check_env(env.unwrapped)
    sb3_check_env(env.unwrapped)
    a, b = gym.make(DRIFT, backend="analytic"), gym.make(DRIFT, backend="analytic")
    oa, _ = a.reset(seed=9)
    ob, _ = b.reset(seed=9)
    assert np.array_equal(oa, ob) and oa.shape == (13,)
    rng = np.random.default_rng(0)
    for _ in range(60):  # past an episode's end and its autoreset by hand
        act = rng.uniform(-1, 1, 4).astype(np.float32)
        ra, rb = a.step(act), b.step(act)
        assert (
            np.array_equal(ra[0], rb[0])
            and ra[1] == rb[1]
            and ra[4]["thermal_shift_x_mm"] == rb[4]["thermal_shift_x_mm"]
        )
        if ra[3]:
            a.reset()
            b.reset()


def test_the_observation_carries_the_last_reading_and_the_info_the_oracles_shift():
    env = gym.make(DRIFT, backend="analytic", base_compensator="models/residual_mlp.json")
    obs, info = env.reset(seed=2)
    weight = env.unwrapped.spaces.orientation_weight_mm_per_rad
    for _ in range(4):
        err = np.array(
            [
                info["measured_error_x_mm"],
                info["measured_error_y_mm"],
                weight * math.radians(info["measured_error_phi_deg"]),
            ]
        )
        np.testing.assert_allclose(obs[-3:], np.clip(err / OBSERVED_ERROR_SCALE_MM, -1, 1), rtol=1e-6, atol=1e-7)
        obs, _, _, _, info = env.step(np.zeros(4, np.float32))
        true_shift = np.hypot(info["thermal_shift_x_mm"], info["thermal_shift_y_mm"])
        assert 0.0 < true_shift < 0.1  # µm to tens of µm: a few kelvin at ~9 µm/K


def test_the_base_ids_do_not_drift_and_their_observation_is_unchanged():
    env = gym.make("FourRRR-v0", backend="analytic")
    obs, info = env.reset(seed=0)
    assert obs.shape == (10,) and env.unwrapped._thermal is None and "thermal_shift_x_mm" not in info
    with pytest.raises(InputError, match="drift must be one of none, thermal"):
        gym.make("FourRRR-v0", drift="hot")
    with pytest.raises(TypeError, match="observe_error: expected True or False"):
        gym.make("FourRRR-v0", observe_error="yes")


def test_a_pickled_copy_of_a_drifting_env_goes_on_as_the_original():
    env = gym.make(DRIFT, backend="analytic").unwrapped
    env.reset(seed=3)
    for _ in range(51):  # a whole episode, then into the next: the drift outlives the episode
        if env.step(np.full(4, 0.2, np.float32))[3]:
            env.reset()
    copy = pickle.loads(pickle.dumps(env))
    for _ in range(5):
        a, b = env.step(np.full(4, -0.1, np.float32)), copy.step(np.full(4, -0.1, np.float32))
        assert np.array_equal(a[0], b[0]) and a[1] == b[1]


def test_the_drift_reaches_the_pymunk_robot_and_the_vector_env_steps_it_in_turn():
    single = gym.make(DRIFT)  # pymunk, the default backend
    obs, _ = single.reset(seed=1)
    assert obs.shape == (13,)
    _, _, _, _, info = single.step(np.zeros(4, np.float32))
    assert np.hypot(info["thermal_shift_x_mm"], info["thermal_shift_y_mm"]) > 0.0
    vec = gym.make_vec(DRIFT, num_envs=4, vectorization_mode="vector_entry_point", backend="analytic")
    sync = gym.vector.SyncVectorEnv([lambda: gym.make(DRIFT, backend="analytic") for _ in range(4)])
    assert not vec.unwrapped.batched
    ov, _ = vec.reset(seed=5)
    os_, _ = sync.reset(seed=5)
    assert np.array_equal(ov, os_)
    for _ in range(3):
        act = np.full((4, 4), 0.3, np.float32)
        a, b = vec.step(act), sync.step(act)
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


class _Echo:
    """A policy that corrects by the last reading's slots: its action is -slot x, per servo 0..2."""

    def predict(self, obs, deterministic=True):
        obs = np.atleast_2d(obs)
        return np.column_stack([-obs[:, -3:], np.zeros(len(obs))]).astype(np.float32), None


def test_a_policy_that_reads_the_last_error_commands_move_by_move():
    from fourrrr.compensation import load_compensator

    base = load_compensator("models/residual_mlp.json")
    meta = {"env_options": {"drift": "thermal", "observe_error": True, "workspace_half_width_mm": 60.0}}
    pol = RLCompensator(_Echo(), base, 3e-4, meta)
    assert pol.needs_feedback
    with pytest.raises(InputError, match="commands one move at a time"):
        pol.command(np.zeros((2, 3)))
    target, prev = np.array([10.0, 5.0, 0.0]), np.zeros(3)
    quiet = pol.command_next(target, prev, np.zeros(3))
    loud = pol.command_next(target, prev, np.array([0.05, 0.0, 0.0]))  # half the slot scale
    np.testing.assert_allclose(quiet, base.command(target[None])[0], atol=0)
    np.testing.assert_allclose(loud - quiet, [-0.5 * 3e-4, 0, 0, 0], atol=1e-12)
    with pytest.raises(InputError, match="last_error_mm"):
        pol.command_next(target, prev, [np.nan, 0, 0])


def test_the_oracle_floor_removes_what_the_drift_did_and_every_method_sees_one_history():
    from fourrrr.compensation import load_compensator

    base = load_compensator("models/residual_mlp.json")
    ev = evaluate_approaches({"base": base, "again": base}, approaches=4, seed=0, backend="analytic", drift=True)
    b = ev["base"]
    np.testing.assert_array_equal(b["shift"], ev["again"]["shift"])
    np.testing.assert_array_equal(b["true"], ev["again"]["true"])
    drifting = rms_stats(b["true"])["pos_rms_um"]
    oracle = oracle_floor(b["true"], b["shift"], b["point"])["pos_rms_um"]
    static = target_only_floor(b["true"], b["point"])["pos_rms_um"]
    still = evaluate_approaches({"base": base}, approaches=4, seed=0, backend="analytic")["base"]
    assert "shift" not in still
    assert oracle < drifting and oracle <= static * 1.05  # the drift changes through the sequence
    assert rms_stats(b["shift"])["pos_rms_um"] > 1.0  # the drift is microns at P1..P8


def test_train_rl_drift_trains_saves_and_loads_a_policy_that_reads_the_last_error(tmp_path, capsys):
    """train_rl.py --drift: the policy trains in the drifting env (13 observations), is tested on a drifting
    robot move by move, and its file loads back as a compensator that needs the last reading."""
    import json

    from fourrrr.rl.policy_file import load_policy
    from fourrrr.rl.train_cli import cli

    out = tmp_path / "drift.json"
    args = ["--drift", "--backend", "analytic", "--total-timesteps", "300", "--learning-starts", "100"]
    args += ["--batch-size", "32", "--seeds", "0", "--approaches", "2", "--workers", "1", "--no-progress"]
    assert cli([*args, "--out", str(out)]) == 0
    meta = json.loads(out.read_text())["payload"]
    assert meta["env_options"]["drift"] == "thermal" and meta["env_options"]["observe_error"] is True
    assert meta["architecture"]["obs_size"] == 13
    row = meta["evaluation"]["per_seed"][0]
    assert row["base_oracle_floor"]["pos_rms_um"] < row["base_true"]["pos_rms_um"]
    policy = load_policy(out)
    assert policy.needs_feedback
    cmd = policy.command_next(np.array([10.0, 0.0, 0.0]), np.zeros(3), np.zeros(3))
    assert cmd.shape == (4,) and np.all(np.isfinite(cmd))
