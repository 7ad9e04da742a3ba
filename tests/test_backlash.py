"""Reducer backlash (issue 27 item 1) in both simulators, the batched one and the env, and the task
variants it poses (issue 26 item 2).

The dead band's definition (docs/spec.md §5): the output lags the held command by b/2 on the side the
joint last moved from; a repeated command keeps the side; a robot just assembled is centred. So with
the encoder's quantisation off, a robot with backlash moving *up* to c is bit for bit a robot without
it commanded to c - b/2 (and *down*: c + b/2): the tests compare exactly.
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import fourrrr  # noqa: F401
from fourrrr.errors import UnreachableMoveError
from fourrrr.model import Geometry, inverse
from fourrrr.model.kinematics import chain_state, servo_jacobian
from fourrrr.model.nongeometric import NonGeometric
from fourrrr.robots.analytic import AnalyticRobot
from fourrrr.robots.presets import BACKLASH_MAX_RAD, BACKLASH_MIN_RAD, PRESETS, robot_spec
from fourrrr.robots.pymunk_robot import PymunkRobot
from fourrrr_env import TASK_EPISODE_STEPS, TASKS

SPEC = robot_spec("paper")
B = SPEC.nongeometric.backlash_rad  # (4,) [rad]
LOW, MID, HIGH = (
    inverse(SPEC.geometry.nominal_of(), np.array([p]))[0] for p in ([-20, -15, 0], [10, 5, 0], [30, 25, 0])
)


def _pair(backend: type, **switch) -> tuple:
    """A robot with the dead band and its twin without, the same errors and noise seed; quantisation
    off (so that c - b/2 is exactly the command the twin holds)."""
    ng = dataclasses.replace(SPEC.nongeometric, encoder_on=False, **switch)
    free = dataclasses.replace(ng, backlash_rad=np.zeros(0))
    return backend(SPEC.geometry, ng, seed=3), backend(SPEC.geometry, free, seed=3)


@pytest.mark.parametrize("backend", [AnalyticRobot, PymunkRobot])
def test_dead_band_by_direction_and_repeat(backend):
    robot, twin = _pair(backend)
    # first move after assembly: centred, no lag
    np.testing.assert_array_equal(robot.move(MID), twin.move(MID))
    # up to HIGH (every joint's command changes sign-wise as HIGH - MID): lags b/2 behind
    up = np.sign(HIGH - MID)
    np.testing.assert_array_equal(robot.move(HIGH), twin.move(HIGH - up * B / 2))
    # the same command again: the side is kept
    np.testing.assert_array_equal(robot.move(HIGH), twin.move(HIGH - up * B / 2))
    # back down to MID: the other side
    np.testing.assert_array_equal(robot.move(MID), twin.move(MID + up * B / 2))


@pytest.mark.parametrize("backend", [AnalyticRobot, PymunkRobot])
def test_the_approach_side_moves_the_platform_by_tens_of_microns(backend):
    """MID from below and from above, noise on: the poses differ by the dead band's effect, ~J⁺ b
    (tens of µm), far more than the servo scatter of a repeated move (a few µm at most)."""
    ng = SPEC.nongeometric
    from_low, from_high = backend(SPEC.geometry, ng, seed=1), backend(SPEC.geometry, ng, seed=1)
    from_low.move(LOW), from_high.move(HIGH)
    a, b = from_low.move(MID), from_high.move(MID)
    # first order: δX = J⁺ δα with δα = the lag difference, (dir_high - dir_low) · b/2 per joint
    state = chain_state(SPEC.geometry, a[None])
    jac = servo_jacobian(SPEC.geometry, state)[0]
    lag = (np.sign(MID - HIGH) - np.sign(MID - LOW)) * B / 2
    predicted = np.linalg.pinv(jac) @ (-lag)
    shift = b - a
    assert 1e3 * np.hypot(*shift[:2]) > 20.0  # µm
    assert np.hypot(*(shift - predicted)[:2]) < 0.15 * np.hypot(*predicted[:2])  # noise and 2nd order


def test_a_refused_move_keeps_the_joint_directions():
    robot, twin = (AnalyticRobot(SPEC.geometry, SPEC.nongeometric, seed=5) for _ in range(2))
    robot.move(LOW), twin.move(LOW)
    with pytest.raises(UnreachableMoveError):
        robot.move(HIGH + 1.0)  # out of reach
    np.testing.assert_array_equal(robot.move(MID), twin.move(MID))


def test_pymunk_replay_after_a_failed_move_keeps_the_directions():
    robot, twin = (PymunkRobot(SPEC.geometry, SPEC.nongeometric, seed=5) for _ in range(2))
    for c in (LOW, HIGH):
        robot.move(c), twin.move(c)
    robot._rebuild()  # what a failed settle does: a fresh world, the moves since the reseed replayed
    np.testing.assert_array_equal(robot.move(MID), twin.move(MID))


def test_presets_draw_the_dead_band_and_keep_the_others():
    assert robot_spec("paper-no-backlash").nongeometric.backlash_rad.size == 0
    assert not robot_spec("nominal").nongeometric.has_backlash
    assert np.all((B >= BACKLASH_MIN_RAD) & (B <= BACKLASH_MAX_RAD))
    for k in (0, 7):
        drawn, paper = robot_spec("paper", k), robot_spec("paper-no-backlash", k)
        assert drawn.geometry == paper.geometry  # drawn after the other errors
        np.testing.assert_array_equal(drawn.nongeometric._phase, paper.nongeometric._phase)
        band = drawn.nongeometric.backlash_rad
        assert band.shape == (4,) and np.all((band >= BACKLASH_MIN_RAD) & (band <= BACKLASH_MAX_RAD))
    assert {"paper", "paper-no-backlash"} <= set(PRESETS) and "backlash" not in PRESETS  # renamed: issue 27
    # a record without a dead band keeps the form it always had (digests of earlier files stand)
    assert "backlash_rad" not in robot_spec("paper-no-backlash").nongeometric.to_dict()
    back = NonGeometric.from_dict(SPEC.nongeometric.to_dict())
    np.testing.assert_array_equal(back.backlash_rad, B)


@pytest.mark.parametrize("robot_name", ["paper-4rrr", "3rrr-120", "4rrr-asym"])
def test_paper_preset_is_the_no_backlash_robot_with_a_dead_band(robot_name):
    """Issue 27: "paper" is "paper-no-backlash" plus a dead band, robot by robot, on every shipped robot:
    the same geometry and every other non-geometric error bit for bit (what lets every figure measured
    before the rename keep its numbers under the new name), and a dead band of a precision reducer."""
    from fourrrr.model.description import load_robot

    desc = load_robot(robot_name)
    for k in (None, 0, 3, 9):
        with_band, without = robot_spec("paper", k, desc), robot_spec("paper-no-backlash", k, desc)
        assert with_band.geometry == without.geometry
        band = with_band.nongeometric.backlash_rad
        assert band.shape == (desc.n_chains,) and np.all((band >= BACKLASH_MIN_RAD) & (band <= BACKLASH_MAX_RAD))
        assert not without.nongeometric.has_backlash
        stripped = dataclasses.replace(with_band.nongeometric, backlash_rad=np.zeros(0))
        assert stripped.to_dict() == without.nongeometric.to_dict()
    if robot_name == "paper-4rrr":  # the embedded robot's own four, 0.0062-0.0095° [deg]
        np.testing.assert_allclose(
            np.degrees(robot_spec("paper").nongeometric.backlash_rad), [0.0062, 0.0089, 0.0071, 0.0095]
        )


def test_the_envs_keep_their_robot_and_the_backlash_task_is_the_paper_preset():
    """FourRRR-v0's default robot is "paper-no-backlash" (its seeded episodes never change);
    FourRRR-Backlash-v0 is preset="paper": seeded rollouts equal those of the explicit preset."""
    kw = {"backend": "analytic", "episode_length": 6}
    pairs = [
        (gym.make("FourRRR-v0", **kw), gym.make("FourRRR-v0", preset="paper-no-backlash", **kw)),
        (gym.make("FourRRR-Backlash-v0", **kw), gym.make("FourRRR-v0", preset="paper", **kw)),
        (gym.make("PlanarRRR-v0", robot="3rrr-120", **kw), gym.make("ThreeRRR-v0", preset="paper-no-backlash", **kw)),
    ]
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (6, 4)).astype(np.float32)
    for a, b in pairs:
        assert a.unwrapped.preset == b.unwrapped.preset
        oa, ob = a.reset(seed=5)[0], b.reset(seed=5)[0]
        np.testing.assert_array_equal(oa, ob)
        for act in actions[:, : a.action_space.shape[0]]:
            (oa, ra, *_), (ob, rb, *_) = a.step(act), b.step(act)
            np.testing.assert_array_equal(oa, ob)
            assert ra == rb
    assert gym.make("FourRRR-v0", **kw).unwrapped.preset == "paper-no-backlash"


def test_the_shipped_models_name_the_robot_they_were_trained_on():
    """The shipped models were trained on the robot now called "paper-no-backlash" and say so; the
    shipped policy is then FourRRR-v0's (not FourRRR-Backlash-v0's)."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    from fourrrr.compensation import load_compensator
    from fourrrr.io.shipped import shipped_model
    from fourrrr.rl.benchmark import policy_task

    for name in ("residual_mlp.json", "residual_mlp_3rrr-120.json", "rl_policy.json"):
        assert json.loads(shipped_model(name).read_text())["payload"]["source"]["preset"] == "paper-no-backlash"
    task = policy_task(load_compensator(shipped_model("rl_policy.json")))
    assert task["env_id"] == "FourRRR-v0" and task["preset"] == "paper-no-backlash"
    script = Path(__file__).resolve().parents[1] / "scripts" / "relabel_presets.py"
    assert subprocess.run([sys.executable, str(script), "--check"], capture_output=True).returncode == 0


def test_the_old_preset_name_is_refused_in_one_line():
    with pytest.raises(ValueError, match=r"unknown preset 'backlash'; known: nominal, paper, paper-no-backlash"):
        robot_spec("backlash")


@pytest.mark.parametrize("bad", [[-1e-4] * 4, [np.nan] * 4, [0.1] * 4, [[1e-4] * 4]])
def test_bad_dead_bands_are_refused(bad):
    with pytest.raises(ValueError, match="backlash_rad"):
        NonGeometric(backlash_rad=np.array(bad))


def test_dead_band_of_another_chain_count_is_refused():
    with pytest.raises(ValueError, match="backlash_rad: 3 dead bands for a robot of 4 chains"):
        AnalyticRobot(SPEC.geometry, NonGeometric(backlash_rad=np.full(3, 1e-4)))


# --- the env and its task variants ---------------------------------------------------------------


def test_env_rollout_lags_by_the_approach():
    """The paper preset's env (with the dead band) against paper-no-backlash's, same seed and actions (the same targets,
    robot errors and noise streams): each step's true pose differs by the dead band's first-order
    effect for the direction each joint moved in."""
    kw = {"backend": "analytic", "episode_length": 12}
    envs = [gym.make("FourRRR-v0", preset=p, **kw) for p in ("paper", "paper-no-backlash")]
    infos = [e.reset(seed=4)[1] for e in envs]
    previous = infos[0]["alpha_cmd_rad"]
    g = Geometry.nominal()
    worst = 0.0
    for _ in range(12):
        a = np.zeros(4, np.float32)
        (_, _, _, _, ib), (_, _, _, _, ip) = (e.step(a) for e in envs)
        held = NonGeometric().quantise(ib["alpha_cmd_rad"])
        direction = np.sign(held - NonGeometric().quantise(previous))
        jac = servo_jacobian(g, chain_state(g, ip["true_pose"][None]))[0]
        predicted = np.linalg.pinv(jac) @ (-direction * B / 2)
        shift = ib["true_pose"] - ip["true_pose"]
        worst = max(worst, float(np.hypot(*(shift - predicted)[:2]) / np.hypot(*predicted[:2])))
        previous = ib["alpha_cmd_rad"]
    assert worst < 0.15


@pytest.mark.parametrize("task_id", sorted(TASKS))
def test_task_variants_pass_both_checkers(task_id):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(task_id, backend="analytic")
    assert env.spec is not None and env.spec.max_episode_steps == TASK_EPISODE_STEPS
    base_id, kwargs = TASKS[task_id]
    for key, value in kwargs.items():
        assert (env.unwrapped.robot.name if key == "robot" else getattr(env.unwrapped, key)) == value
    check_env(env.unwrapped)
    sb3_check_env(env.unwrapped)
    # the vector entry point of the env it is, with the registered limit
    vec = gym.make_vec(task_id, num_envs=4, backend="analytic")
    assert vec.unwrapped.limit == TASK_EPISODE_STEPS and type(vec.unwrapped).single_env_class.env_id == base_id
    assert gym.spec("FourRRR-v0").max_episode_steps is None and gym.spec("PlanarRRR-v0").max_episode_steps is None


def test_task_limit_is_the_envs_default_episode_length():
    from fourrrr.rl.spaces import EPISODE_LENGTH

    assert TASK_EPISODE_STEPS == EPISODE_LENGTH
