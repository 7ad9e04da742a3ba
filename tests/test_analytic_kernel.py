"""The compiled equilibrium (robots/analytic_kernel.py) against the batch's numpy path.

Both paths evaluate the same formulas in the same order, so a row's pose agrees to the solver's
tolerance, ``FORWARD_TOL_MM`` = 1e-9 mm (POSE_TOL_MM), whatever libm the two call; the pins' sides
and every error are the same. Rows the kernel flags (a capped step, far from the start; out of reach)
go through the numpy path, so their results are the numpy path's to the bit.
"""

from __future__ import annotations

import importlib.util
import sys

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from vector_infos import POSE_TOL_MM

import fourrrr  # noqa: F401  (registers the envs)
from fourrrr.errors import InputError, UnreachableMoveError
from fourrrr.model import Geometry, inverse
from fourrrr.model.description import load_robot
from fourrrr.robots import analytic_batch, analytic_kernel
from fourrrr.robots.analytic import TORQUE_TO_NM
from fourrrr.robots.analytic_batch import AnalyticBatch
from fourrrr.robots.presets import make_robot

pytest.importorskip("numba")

ROWS = 5
TORQUE_TOL_NM = 1e-6  # 5,000 N·m/rad times an angle within ~1e-11 rad (tests/test_vector_env.py) [N·m]


def _batches(robot: str, preset: str, robot_seed: int) -> tuple[AnalyticBatch, AnalyticBatch]:
    """The same ROWS robots of ``preset`` in a kernel batch and a numpy batch (twins, same streams)."""
    desc = load_robot(robot)
    pair = []
    for kernel in (True, False):
        batch = AnalyticBatch(desc, ROWS, kernel=kernel)
        for i in range(ROWS):
            s = robot_seed + i
            batch.load(i, make_robot(preset, backend="analytic", seed=s, robot_seed=s, robot=desc))
        pair.append(batch)
    return pair[0], pair[1]


def _move_both(fast: AnalyticBatch, slow: AnalyticBatch, cmds, guess) -> str | None:
    """Move both batches; assert the same outcome: the same error text, or the same poses, torques
    and sides to the tolerance. Returns the error text (None when the move succeeded)."""
    outcome = []
    for batch in (fast, slow):
        try:
            batch.move(np.arange(ROWS), cmds, guess=guess)
            outcome.append(None)
        except UnreachableMoveError as exc:
            outcome.append(str(exc))
    assert outcome[0] == outcome[1]
    np.testing.assert_allclose(fast.pose, slow.pose, rtol=0, atol=POSE_TOL_MM)
    np.testing.assert_allclose(fast.torque * TORQUE_TO_NM, slow.torque * TORQUE_TO_NM, rtol=0, atol=TORQUE_TOL_NM)
    assert np.array_equal(fast.side, slow.side)
    return outcome[0]


@settings(max_examples=12, deadline=None)
@given(
    robot_seed=st.integers(0, 10_000),
    cmd_seed=st.integers(0, 2**32 - 1),
    robot=st.sampled_from(["paper-4rrr", "3rrr-120", "4rrr-asym"]),
    preset=st.sampled_from(["paper-no-backlash", "paper"]),
    offset_rad=st.sampled_from([2e-3, 0.05, 0.5]),
    guess_off_mm=st.sampled_from([0.0, 80.0]),
)
def test_kernel_equals_the_numpy_path(robot_seed, cmd_seed, robot, preset, offset_rad, guess_off_mm):
    """Three moves of five robots, commands up to ``offset_rad`` off the nominal inverse of a target
    (0.5 rad: some out of reach), first iterates ``guess_off_mm`` away (80 mm: a capped first step,
    which the kernel hands to the numpy path): the same outcome, move by move."""
    fast, slow = _batches(robot, preset, robot_seed)
    desc = load_robot(robot)
    nominal = Geometry.nominal(desc)
    rng = np.random.default_rng(cmd_seed)
    for _ in range(3):
        targets = np.column_stack([rng.uniform(-60, 60, (ROWS, 2)), rng.uniform(-0.1, 0.1, ROWS)])
        cmds = inverse(nominal, targets) + rng.uniform(-offset_rad, offset_rad, (ROWS, desc.n_chains))
        _move_both(fast, slow, cmds, targets + [guess_off_mm, 0.0, 0.0])


def test_flagged_rows_take_the_numpy_path(monkeypatch):
    """A first iterate 80 mm off caps the step: the kernel flags those rows, and the numpy path solves
    exactly them, from the start."""
    fast, slow = _batches("paper-4rrr", "paper-no-backlash", 3)
    solved = []
    numpy_path = AnalyticBatch._settle_numpy

    def spy(self, rows, rest, side, guess):
        solved.append(rows.copy())
        return numpy_path(self, rows, rest, side, guess)

    monkeypatch.setattr(AnalyticBatch, "_settle_numpy", spy)
    targets = np.array([[10.0, -5.0, 0.02]] * ROWS)
    guess = targets.copy()
    guess[[1, 3], 0] += 80.0
    cmds = inverse(Geometry.nominal(load_robot("paper-4rrr")), targets)
    solved.clear()
    fast.move(np.arange(ROWS), cmds, guess=guess)
    assert [r.tolist() for r in solved] == [[1, 3]]
    slow.move(np.arange(ROWS), cmds, guess=guess)
    assert np.array_equal(fast.pose[[1, 3]], slow.pose[[1, 3]])
    np.testing.assert_allclose(fast.pose, slow.pose, rtol=0, atol=POSE_TOL_MM)


def test_unreachable_row_is_named_and_nothing_moves():
    fast, slow = _batches("paper-4rrr", "paper-no-backlash", 11)
    targets = np.zeros((ROWS, 3))
    cmds = inverse(Geometry.nominal(load_robot("paper-4rrr")), targets)
    _move_both(fast, slow, cmds, targets)
    before = fast.pose.copy()
    cmds[2] -= 1.0
    assert "robot 2" in (_move_both(fast, slow, cmds, targets) or "")
    assert np.array_equal(fast.pose, before)


def test_kernel_without_numba_is_refused(monkeypatch):
    monkeypatch.setattr(analytic_batch, "kernel_available", lambda: False)
    with pytest.raises(InputError, match="kernel: the compiled equilibrium needs numba"):
        AnalyticBatch(load_robot("paper-4rrr"), 2, kernel=True)
    assert AnalyticBatch(load_robot("paper-4rrr"), 2).kernel is False
    assert AnalyticBatch(load_robot("paper-4rrr"), 2, kernel=False).kernel is False


def test_a_numba_that_does_not_import_warns_and_the_numpy_path_runs(monkeypatch):
    """A numba built for another numpy fails at import: the batch says why, once, and runs numpy."""
    monkeypatch.setattr(analytic_kernel, "_available", None)
    real_find_spec = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: object() if name == "numba" else real_find_spec(name, *a)
    )
    monkeypatch.setitem(sys.modules, "numba", None)  # installed, but import numba raises ImportError
    with pytest.warns(RuntimeWarning, match=r"numba is installed but does not import \(ModuleNotFoundError"):
        assert analytic_kernel.kernel_available() is False
    assert AnalyticBatch(load_robot("paper-4rrr"), 2).kernel is False  # asked once: no second warning


def test_the_vector_env_says_whether_it_runs_compiled():
    kw = {"num_envs": 4, "vectorization_mode": "vector_entry_point"}
    batched = gym.make_vec("FourRRR-v0", backend="analytic", **kw)
    assert batched.unwrapped.batched and batched.unwrapped.compiled
    looped = gym.make_vec("FourRRR-v0", backend="pymunk", **kw)
    assert not looped.unwrapped.batched and not looped.unwrapped.compiled
