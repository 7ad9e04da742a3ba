"""Whether a robot description can be assembled and used (SPEC §11): its servos, its home pose and
its workspace clear of reach limits and singularities.

:func:`check_robot` is what :func:`fourrrr.model.description.parse_robot` runs on every robot
file: one line naming the chain or key of the first problem it finds.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from fourrrr.errors import InputError

if TYPE_CHECKING:  # the description module imports this one
    from fourrrr.model.description import ChainSpec, RobotDescription

MAX_STIFFNESS_RATIO = 1e3  # relative stiffnesses spread wider than this are not one robot's servos [-]
#: Smallest |sin(theta_n - alpha_n)| accepted at home: a chain closer to stretched or folded is at
#: a serial singularity (its servo Jacobian blows up). 0.1 is 5.7° from it; the paper's robot has 0.69.
MIN_CHAIN_SINE = 0.1
#: Smallest accepted ratio of J1's smallest to largest singular value at home (rows [e(θ), r sin(θ-γ)]
#: scaled by the platform radius): below it the platform is near a parallel singularity, where
#: it gains a degree of freedom. The paper's robot has 0.71; the shipped 3RRR 0.69.
MIN_J1_CONDITION = 0.05
#: Grid points per side on which the study square is checked for reach and singularity [-].
WORKSPACE_CHECK_GRID = 9


def _check_stiffness(chains: tuple[ChainSpec, ...]) -> None:
    k = [c.stiffness for c in chains]
    if max(k) / min(k) > MAX_STIFFNESS_RATIO:
        i = int(np.argmin(k))
        raise InputError(
            f"chains[{i + 1}].stiffness: relative stiffnesses spread {max(k) / min(k):.3g}×, more than "
            f"{MAX_STIFFNESS_RATIO:g}×; one servo that weak does not hold its chain"
        )


def _chain_terms(
    robot: RobotDescription, poses: npt.NDArray[np.float64]
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """(cos_arg, sin(theta - alpha), J1 rows scaled, |C_n - O_n| [mm]) of the nominal robot at poses (m, 3)."""
    gamma = robot.angle[None, :] + poses[:, 2:3]
    cx = poses[:, 0:1] + robot.radius * np.cos(gamma)
    cy = poses[:, 1:2] + robot.radius * np.sin(gamma)
    dx, dy = cx - robot.base[:, 0], cy - robot.base[:, 1]
    dist = np.hypot(dx, dy)
    cos_arg = (robot.L1**2 + dist**2 - robot.L2**2) / (2 * robot.L1 * dist)
    alpha = np.arctan2(dy, dx) + robot.mode * np.arccos(np.clip(cos_arg, -1.0, 1.0))
    theta = np.arctan2(
        cy - robot.base[:, 1] - robot.L1 * np.sin(alpha), cx - robot.base[:, 0] - robot.L1 * np.cos(alpha)
    )
    arc = robot.orientation_arc_mm_per_rad
    j1 = np.stack([np.cos(theta), np.sin(theta), robot.radius * np.sin(theta - gamma) / arc], axis=-1)
    return cos_arg, np.sin(theta - alpha), j1, dist


def _at(pose: npt.NDArray[np.float64]) -> str:
    """A pose in a message: "(x, y) mm", with phi in degrees where it is not 0."""
    x, y, phi = pose
    return f"({x:g}, {y:g}) mm" + (f", phi {math.degrees(phi):g}°" if phi else "")


def _check_pose(robot: RobotDescription, poses: npt.NDArray[np.float64], what: str) -> None:
    with np.errstate(all="ignore"):
        cos_arg, sine, j1, dist = _chain_terms(robot, poses)
    out = ~(np.abs(cos_arg) < 1.0)
    if out.any():
        i, n = np.argwhere(out)[0]
        lo, hi = abs(robot.L1[n] - robot.L2[n]), robot.L1[n] + robot.L2[n]
        raise InputError(
            f"chains[{n + 1}]: cannot reach {what} {_at(poses[i])}: |C{n + 1} - O{n + 1}| = {dist[i, n]:.3f} mm is outside "
            f"its reach |L1 - L2| .. L1 + L2 = {lo:.3f} .. {hi:.3f} mm"
        )
    weak = np.abs(sine) < MIN_CHAIN_SINE
    if weak.any():
        i, n = np.argwhere(weak)[0]
        raise InputError(
            f"chains[{n + 1}]: at {what} {_at(poses[i])} the chain is near a serial singularity "
            f"(|sin(theta - alpha)| = {abs(sine[i, n]):.3f} < {MIN_CHAIN_SINE}: links nearly stretched or folded)"
        )
    s = np.linalg.svd(j1, compute_uv=False)
    cond = s[:, -1] / s[:, 0]
    if (cond < MIN_J1_CONDITION).any():
        i = int(np.argmin(cond))
        raise InputError(
            f"chains: at {what} {_at(poses[i])} the platform is near a parallel singularity (J1's singular "
            f"value ratio {cond[i]:.3g} < {MIN_J1_CONDITION}): the chains' follower links do not hold its 3 DOF"
        )


def check_robot(robot: RobotDescription) -> None:
    """Refuse a robot that cannot be assembled or used: home out of reach or near a singularity,
    or a study square (phi = 0) or calibration square turned by ±phi_half_range_deg with such
    points (one line naming the chain or key)."""
    _check_stiffness(robot.chains)
    _check_pose(robot, np.zeros((1, 3)), "the home pose")
    h = robot.workspace.half_width_mm
    g = np.linspace(-h, h, WORKSPACE_CHECK_GRID)
    gx, gy = np.meshgrid(g, g)
    grid = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])
    try:
        _check_pose(robot, grid, "the study-square point")
    except InputError as exc:
        raise InputError(f"workspace.half_width_mm = {h:g}: {exc}") from None
    # Plans that vary phi turn the platform by up to ±phi_half_range_deg on the calibration square.
    phi = math.radians(robot.workspace.phi_half_range_deg)
    if phi > 0:
        c = np.linspace(-robot.workspace.calibration_half_width_mm, robot.workspace.calibration_half_width_mm, 5)
        cx, cy = (a.ravel() for a in np.meshgrid(c, c))
        turned = np.concatenate([np.column_stack([cx, cy, np.full(cx.size, s * phi)]) for s in (1.0, -1.0)])
        try:
            _check_pose(robot, turned, "the turned calibration-square point")
        except InputError as exc:
            raise InputError(f"workspace.phi_half_range_deg = {robot.workspace.phi_half_range_deg:g}: {exc}") from None
