"""FourRRR-v0 after a failed move (issue 12, class 8): the documented exception is the raised one,
and the env goes on exactly as if the failing step had never been called (or demands a reset).

The failing commands come from a huge ``action_scale_rad`` (0.5 or 1 rad at |action| = 1, 250
or 500 times the default): the pymunk world flies apart on some (``SimulationError``), others
are out of reach (``WorkspaceError``). Every comparison is exact: a restored env must be
bit-identical to a twin that never took the failing step.
"""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest
from test_env import _same

from fourrrr.errors import InputError, MoveError
from fourrrr.measure.cell import SimulatedCell
from fourrrr.model.geometry import Geometry
from fourrrr.model.kinematics import WorkspaceError, inverse
from fourrrr.robots.analytic import AnalyticRobot
from fourrrr.robots.pymunk_robot import SimulationError
from fourrrr_env.env import FourRRREnv

SEED = 0
# Measured with seed 0, at each of the first 4 targets (after GOOD[:t]):
DIVERGING_SCALE_RAD = 0.5  # |action| = 1 turns a servo by 0.5 rad (29°) [rad]
DIVERGING = np.ones(4, np.float32)  # pymunk: "simulation diverged after 400-900 steps" (analytic: reachable)
UNREACHABLE_SCALE_RAD = 1.0  # [rad]
UNREACHABLE = -np.ones(4, np.float32)  # both backends: kinematics.forward finds no pose
GOOD = [
    np.array(a, np.float32)
    for a in ([0.01, -0.02, 0.0, 0.01], [-0.01, 0.0, 0.02, 0.0], [0.0, 0.01, -0.01, 0.02], [0.02, 0.0, 0.0, -0.01])
]


def _pair(backend: str, scale_rad: float, **kw) -> tuple[FourRRREnv, FourRRREnv]:
    envs = tuple(FourRRREnv(backend=backend, action_scale_rad=scale_rad, episode_length=10, **kw) for _ in range(2))
    for e in envs:
        e.reset(seed=SEED)
    return envs


def _assert_same_steps(env, twin, actions) -> None:
    for a in actions:
        r1, r2 = env.step(a), twin.step(a)
        assert _same(r1[0], r2[0]) and r1[1] == r2[1] and r1[2:4] == r2[2:4] and _same(r1[4], r2[4])


def _fail(env, action, expected: type[Exception]) -> Exception:
    with pytest.raises(MoveError) as info:
        env.step(action)
    assert isinstance(info.value, expected)
    return info.value


CASES = [
    ("pymunk", DIVERGING_SCALE_RAD, DIVERGING, SimulationError),
    ("pymunk", UNREACHABLE_SCALE_RAD, UNREACHABLE, WorkspaceError),
    ("analytic", UNREACHABLE_SCALE_RAD, UNREACHABLE, WorkspaceError),
]


@pytest.mark.parametrize("backend, scale_rad, action, expected", CASES)
def test_failed_step_leaves_the_env_as_if_it_was_never_called(backend, scale_rad, action, expected):
    env, twin = _pair(backend, scale_rad)
    exc = _fail(env, action, expected)
    assert type(exc).__name__ in FourRRREnv.__doc__  # the raised type is the documented one
    _assert_same_steps(env, twin, GOOD[:2])
    # after some good steps too (the failure is not only at the episode start)
    exc = _fail(env, action, expected)
    _assert_same_steps(env, twin, GOOD[2:])
    assert env.unwrapped.np_random.bit_generator.state == twin.unwrapped.np_random.bit_generator.state


def test_failed_settle_is_restored_too(monkeypatch):
    """The other SimulationError, a settle that spends its step budget, restores as exactly."""
    from fourrrr.robots import pymunk_robot as sim

    env, twin = _pair("pymunk", DIVERGING_SCALE_RAD)
    _assert_same_steps(env, twin, GOOD[:1])
    monkeypatch.setattr(sim, "MAX_SETTLE_STEPS", 20)  # no move settles in 20 steps
    with pytest.raises(SimulationError, match="did not settle within 20 steps"):
        env.step(GOOD[1])
    monkeypatch.undo()
    _assert_same_steps(env, twin, GOOD[1:])


@pytest.mark.parametrize("backend, scale_rad, action, expected", CASES)
def test_pickled_copy_after_a_failure_equals_the_original(backend, scale_rad, action, expected):
    env, _ = _pair(backend, scale_rad)
    env.step(GOOD[0])
    _fail(env, action, expected)
    clone = pickle.loads(pickle.dumps(env))
    assert clone._t == env._t == 1
    _assert_same_steps(env, clone, GOOD[1:])


@pytest.mark.parametrize(
    "bad, index", [(np.array([0, 0, np.nan, 0], np.float32), 2), (np.array([np.inf, 0, 0, 0], np.float32), 0)]
)
def test_non_finite_action_after_a_failure_is_still_a_plain_value_error(bad, index):
    env, twin = _pair("pymunk", DIVERGING_SCALE_RAD)
    with pytest.raises(MoveError):
        env.step(DIVERGING)
    with pytest.raises(ValueError, match=rf"action\[{index}\]") as info:
        env.step(bad)
    assert type(info.value) is InputError  # refused before any move: not a WorkspaceError
    _assert_same_steps(env, twin, GOOD[:1])


class _ForgetfulCell:
    """A lab-like cell (no ``restores_failed_move``): after a failed move nobody knows where it is."""

    def __init__(self):
        self._cell = SimulatedCell(AnalyticRobot(Geometry.nominal()))

    def reset(self, seed=None):
        self._cell.reset(seed)

    def move(self, alpha_cmd):
        return self._cell.move(alpha_cmd)


def test_cell_that_cannot_restore_demands_a_reset():
    env, fresh = (
        FourRRREnv(cell=_ForgetfulCell(), action_scale_rad=UNREACHABLE_SCALE_RAD, episode_length=10) for _ in range(2)
    )
    env.reset(seed=SEED)
    env.step(GOOD[0])
    with pytest.raises(WorkspaceError):
        env.step(UNREACHABLE)
    with pytest.raises(gym.error.ResetNeeded, match="failed"):
        env.step(GOOD[1])
    with pytest.raises(gym.error.ResetNeeded, match="failed"):  # a copy demands it as well
        pickle.loads(pickle.dumps(env)).step(GOOD[1])
    o1, i1 = env.reset(seed=3)
    o2, i2 = fresh.reset(seed=3)
    assert _same(o1, o2) and _same(i1, i2)
    _assert_same_steps(env, fresh, GOOD)


class _FarHomeCompensator:
    """A broken base compensator: its commands are 1 rad off, out of reach everywhere."""

    def command(self, poses):
        return inverse(Geometry.nominal(), np.atleast_2d(poses)) + 1.0


def test_failed_reset_demands_a_reset():
    env = FourRRREnv(backend="analytic", base_compensator=_FarHomeCompensator())
    with pytest.raises(WorkspaceError):
        env.reset(seed=1)
    with pytest.raises(gym.error.ResetNeeded, match="reset"):
        env.step(GOOD[0])
