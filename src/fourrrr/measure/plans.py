"""Measurement plans: target poses of a campaign, shape (n, 3) [mm, mm, rad] (SPEC §6).

Grids are row-major with y in the outer loop. :data:`PLANS` names the 48-pose calibration plans
that the CLI and the studies offer (a new plan: a builder and a line there). A plan is laid over
a robot's workspace (SPEC §11): its calibration square ``calibration_half_width_mm`` and, for
the orientations, its ``phi_half_range_deg`` relative to the paper's; on the paper's robot the
plans are the paper's. The held-out points P1..P8 sit at half the calibration half width.

A builder may return (k, 6) instead: each row's target pose, then the pose the robot is to come
from to it (a campaign's ``approach_from``; :func:`plan_approaches`). Every other plan approaches
each pose from home, the paper's protocol.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from typing import cast

import numpy as np
import numpy.typing as npt

from fourrrr.errors import InputError
from fourrrr.measure.design import select_poses_integrated
from fourrrr.model.description import DEFAULT_ROBOT, RobotDescription, expect_robot
from fourrrr.model.geometry import Geometry
from fourrrr.model.kinematics import WorkspaceError, home_command, inverse

FloatArray = npt.NDArray[np.float64]

PLAN_HALF_WIDTH_MM = 60.0  # half side of the paper's calibration square, [-60, 60]² mm [mm]
PLAN_GRID_SIDE = 7  # the paper's grid: 7 × 7 poses at 20 mm, the origin left out [-]
MAP_GRID_SIDE = 25  # error maps: 25 × 25 poses at 5 mm [-]
PLAN_POSES = 48  # the paper's measurement budget, that of every named plan [-]
VARIED_PHI_DEG = 2.0  # orientation of the varied-phi plan's checkerboard, ± this [deg]
# the direction-varied plan comes to each pose once from home and once from a start this far from it
# (10 mm moves a joint of the paper's robot by ~3°, through any precision reducer's dead band, < 0.01°) [mm]
APPROACH_OFFSET_MM = 10.0
APPROACH_DIRECTIONS = 36  # headings of the start poses tried around each target [-]
APPROACH_PHI_DEG = (0.0, -1.0, 1.0)  # their orientations relative to the target's, on the paper's robot [deg]


def _readonly(a: FloatArray) -> FloatArray:
    a.setflags(write=False)
    return a


def _grid_axis(n_side: int, half_width_mm: float) -> FloatArray:
    if int(n_side) != n_side or n_side < 2:
        raise InputError(f"n_side must be an integer >= 2, got {n_side}")
    if not (np.isfinite(half_width_mm) and half_width_mm > 0):
        raise InputError(f"half_width_mm must be finite and > 0, got {half_width_mm}")
    n = int(n_side)
    spacing = 2.0 * half_width_mm / (n - 1)
    return cast(FloatArray, (np.arange(n) - (n - 1) / 2.0) * spacing)  # exactly symmetric, exact zero for odd n


def grid_plan(
    n_side: int = PLAN_GRID_SIDE,
    half_width_mm: float = PLAN_HALF_WIDTH_MM,
    phi_rad: float = 0.0,
    include_origin: bool = False,
) -> FloatArray:
    """A square grid of poses, shape (k, 3) [mm, mm, rad].

    ``n_side`` points per side over [-half_width_mm, half_width_mm]², all at orientation
    ``phi_rad``. Order: row-major with y in the outer loop (y ascending, then x ascending).
    ``include_origin=False`` drops the pose (0, 0) (home), present for odd ``n_side``.
    """
    axis = _grid_axis(n_side, half_width_mm)
    yy, xx = np.meshgrid(axis, axis, indexing="ij")
    pts = np.column_stack([xx.ravel(), yy.ravel(), np.full(xx.size, float(phi_rad))])
    if not include_origin:
        pts = pts[~((pts[:, 0] == 0.0) & (pts[:, 1] == 0.0))]
    return pts


def dense_grid(n: int = MAP_GRID_SIDE, half_width_mm: float = PLAN_HALF_WIDTH_MM, phi_rad: float = 0.0) -> FloatArray:
    """Dense grid for error maps (origin included), shape (n², 3) [mm, mm, rad], order as :func:`grid_plan`."""
    return grid_plan(n, half_width_mm, phi_rad, include_origin=True)


def varied_phi_plan(
    n_side: int = PLAN_GRID_SIDE,
    half_width_mm: float = PLAN_HALF_WIDTH_MM,
    phi_amp_deg: float = VARIED_PHI_DEG,
    include_origin: bool = False,
) -> FloatArray:
    """The :func:`grid_plan` grid with orientation varied, shape (k, 3) [mm, mm, rad].

    phi = +phi_amp_deg on the grid's "black" squares ((ix + iy) even, ix, iy the grid
    indices from the -x, -y corner) and -phi_amp_deg on the "white" ones: a checkerboard.
    With phi varied the 28 parameters become identifiable (SPEC §8).
    """
    base = grid_plan(n_side, half_width_mm, 0.0, include_origin=True)
    axis = _grid_axis(n_side, half_width_mm)
    spacing = axis[1] - axis[0]
    ix = np.rint((base[:, 0] - axis[0]) / spacing).astype(int)
    iy = np.rint((base[:, 1] - axis[0]) / spacing).astype(int)
    amp = math.radians(phi_amp_deg)
    base[:, 2] = np.where((ix + iy) % 2 == 0, amp, -amp)
    if not include_origin:
        base = base[~((base[:, 0] == 0.0) & (base[:, 1] == 0.0))]
    return base


#: The paper's calibration plan (Step 1): 7 × 7 grid at 20 mm over [-60, 60]² mm without
#: the origin, phi = 0; shape (48, 3) [mm, mm, rad], row-major, y outer loop.
CALIBRATION_PLAN: FloatArray = _readonly(grid_plan(PLAN_GRID_SIDE, PLAN_HALF_WIDTH_MM))

#: Names of the held-out test points (SPEC §6).
TEST_POINT_NAMES: tuple[str, ...] = tuple(f"P{k}" for k in range(1, 9))
# P1..P8 in units of their offset h from home (SPEC §6: the paper's h = 30 mm).
_TEST_POINT_PATTERN = ((1, 0), (0, 1), (1, 1), (-1, 0), (-1, 1), (0, -1), (-1, -1), (1, -1))


def test_points(robot: RobotDescription = DEFAULT_ROBOT) -> FloatArray:
    """Held-out test points P1..P8 (SPEC §6) of ``robot`` (default: the paper's), shape (8, 3)
    [mm, mm, rad]: x, y in {-h, 0, h} with h = half the calibration half width (paper: 30 mm), phi = 0."""
    h = expect_robot(robot, "test_points").workspace.calibration_half_width_mm / 2.0
    return np.array([[sx * h, sy * h, 0.0] for sx, sy in _TEST_POINT_PATTERN], dtype=np.float64)


test_points.__test__ = False  # type: ignore[attr-defined]  # not a pytest test when imported into a test module

#: The paper's held-out test points P1..P8 (SPEC §6), shape (8, 3) [mm, mm, rad].
TEST_POINTS: FloatArray = _readonly(test_points())

OPTIMAL_PHI_DEG = (-2.0, 0.0, 2.0)  # orientations offered to the pose selection [deg]
OPTIMAL_GRID_SIDE = 13  # candidate grid per orientation over the 120 mm square (10 mm spacing)
# optimal48 is I-optimal for the compensated error over the square at these orientations, for the
# geometry and a reducer's periodic joint error of any period the learned model looks for. Chosen
# D-optimal instead (the most information on the parameters), its poses sat at the square's edges:
# for the geometry alone every method, the fit floor included, was 1.4x the grid's error at P1..P8
# (paper-no-backlash preset robots 0..4); with a 6-harmonic joint error too, 3 % above the grid there (6.6
# against 6.4 µm over 10 moves, bias 2.9 against 2.3). The I-optimal plan is at or below the grid on every
# figure (docs/accuracy.md)


def optimal_plan(
    budget: int = PLAN_POSES,
    n_side: int = OPTIMAL_GRID_SIDE,
    half_width_mm: float = PLAN_HALF_WIDTH_MM,
    phi_deg: Sequence[float] = OPTIMAL_PHI_DEG,
    model: Geometry | None = None,
) -> FloatArray:
    """Greedy I-optimal plan (:func:`fourrrr.measure.design.select_poses_integrated`) of ``budget``
    poses from a grid of ``n_side`` ² candidates per orientation of ``phi_deg`` over the square of
    ``half_width_mm``: the lowest mean variance of the predicted error over those candidates, for the
    geometry and a periodic joint error per chain, averaged over the reducer periods; the same
    measurement budget as the paper's. model: the nominal robot the information is of (default: the
    paper's)."""
    axis = _grid_axis(n_side, half_width_mm)
    cand = np.array([[x, y, np.radians(p)] for p in phi_deg for y in axis for x in axis])
    return select_poses_integrated(cand, budget, model)


def _phi_scale(robot: RobotDescription) -> float:
    """The robot's orientation range relative to the paper's [-]: a plan's phi scale."""
    return robot.workspace.phi_half_range_deg / DEFAULT_ROBOT.workspace.phi_half_range_deg


def _paper48(robot: RobotDescription = DEFAULT_ROBOT) -> FloatArray:
    """the paper's 7 x 7 grid without home, at phi = 0"""
    return grid_plan(PLAN_GRID_SIDE, robot.workspace.calibration_half_width_mm)


def _varied_phi(robot: RobotDescription = DEFAULT_ROBOT) -> FloatArray:
    """the same grid, phi +-2 deg as a checkerboard"""
    amp = VARIED_PHI_DEG * _phi_scale(robot)
    return varied_phi_plan(PLAN_GRID_SIDE, robot.workspace.calibration_half_width_mm, amp)


def direction_varied_plan(
    n_side: int = PLAN_GRID_SIDE,
    half_width_mm: float = PLAN_HALF_WIDTH_MM,
    offset_mm: float = APPROACH_OFFSET_MM,
    model: Geometry | None = None,
    phi_scale: float = 1.0,
) -> FloatArray:
    """Each pose approached from both sides: shape (2k, 6) [mm, mm, rad] rows of (target, the pose
    approached from). The targets are the :func:`grid_plan` grid's "black" squares ((ix + iy) even,
    the origin left out: k = 24 of the 7 × 7 grid), each twice in a row: from home, then from a start
    ``offset_mm`` away chosen so that every joint of ``model`` (default: the paper's nominal robot)
    comes the other way, the most joints and then the largest smallest joint move of the
    :data:`APPROACH_DIRECTIONS` headings × :data:`APPROACH_PHI_DEG` (× ``phi_scale``) orientations tried."""
    model = Geometry.nominal() if model is None else model
    base = grid_plan(n_side, half_width_mm, 0.0, include_origin=True)
    axis = _grid_axis(n_side, half_width_mm)
    spacing = axis[1] - axis[0]
    ix = np.rint((base[:, 0] - axis[0]) / spacing).astype(int)
    iy = np.rint((base[:, 1] - axis[0]) / spacing).astype(int)
    t = base[((ix + iy) % 2 == 0) & ~((base[:, 0] == 0.0) & (base[:, 1] == 0.0))]
    home = home_command(model)
    heading = 2 * np.pi * np.arange(APPROACH_DIRECTIONS) / APPROACH_DIRECTIONS
    dphi = np.radians(np.asarray(APPROACH_PHI_DEG) * phi_scale)
    offsets = np.array([[offset_mm * np.cos(h), offset_mm * np.sin(h), p] for p in dphi for h in heading])
    rows = []
    for target in t:
        cmd = inverse(model, target)
        want = np.sign(cmd - home)  # from home the joints come this way; the start must lie on that side
        best, key = None, (-1, -np.inf)
        for cand in target + offsets:
            try:
                start = inverse(model, cand)
            except WorkspaceError:
                continue
            d = (start - cmd) * want
            k = (int(np.sum(d > 0)), float(np.min(d)))
            if k > key:
                best, key = cand, k
        if best is None:
            raise InputError(f"direction-varied plan: no start pose {offset_mm:g} mm from target {target} is in reach")
        rows += [np.hstack([target, np.zeros(3)]), np.hstack([target, best])]
    return np.array(rows, dtype=np.float64)


def _direction_varied(robot: RobotDescription = DEFAULT_ROBOT) -> FloatArray:
    """24 grid poses, each approached from home and from the other side (backlash)"""
    return direction_varied_plan(
        PLAN_GRID_SIDE,
        robot.workspace.calibration_half_width_mm,
        model=Geometry.nominal(robot),
        phi_scale=_phi_scale(robot),
    )


def _optimal48(robot: RobotDescription = DEFAULT_ROBOT) -> FloatArray:
    """48 I-optimal poses (geometry + reducer joint errors)"""
    phi = tuple(p * _phi_scale(robot) for p in OPTIMAL_PHI_DEG)
    half = robot.workspace.calibration_half_width_mm
    return optimal_plan(PLAN_POSES, OPTIMAL_GRID_SIDE, half, phi, Geometry.nominal(robot))


#: Named calibration plans, 48 measured poses each: name -> builder (robot description, default the
#: paper's -> poses (48, 3) [mm, mm, rad], or (48, 6) with the pose each is approached from); the
#: builder's docstring, one line, is its ``--plan`` help.
PLANS: dict[str, Callable[..., FloatArray]] = {
    "paper48": _paper48,
    "varied-phi": _varied_phi,
    "optimal48": _optimal48,
    "direction-varied": _direction_varied,
}


@functools.cache
def _built(name: str, robot: RobotDescription) -> FloatArray:
    # each plan is built once per robot (optimal48 takes an I-optimal search, 3-4 s), then handed out as copies
    return _readonly(np.array(PLANS[name](robot), dtype=np.float64))


def plan(name: str, robot: RobotDescription = DEFAULT_ROBOT) -> FloatArray:
    """A named plan from :data:`PLANS` over ``robot``'s workspace (default: the paper's robot),
    shape (k, 3) [mm, mm, rad] (a copy): its targets."""
    return _plan_rows(name, robot)[:, :3].copy()


def plan_approaches(name: str, robot: RobotDescription = DEFAULT_ROBOT) -> FloatArray | None:
    """The poses (k, 3) [mm, mm, rad] a named plan comes to each target from (a campaign's
    ``approach_from``), or None: every target from home."""
    rows = _plan_rows(name, robot)
    return rows[:, 3:6].copy() if rows.shape[1] == 6 else None


def _plan_rows(name: str, robot: RobotDescription) -> FloatArray:
    if name not in PLANS:
        raise InputError(f"unknown plan {name!r}; known: {', '.join(PLANS)}")
    return _built(name, expect_robot(robot, f"plan {name!r}"))
