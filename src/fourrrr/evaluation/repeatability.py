"""Pose repeatability after ISO 9283 (SPEC §7, the paper's Eqs. 14–16 and Table III).

The robot cycles through the test points P6 -> P5 -> ... -> P1, ``cycles`` times,
commanding the inverse kinematics of its model (nominal by default); each attained
position is measured. Per point j, over its n attained positions:

    barycentre  (x̄, ȳ) = mean of the attained positions
    l_i         = |(x_i, y_i) - (x̄, ȳ)|
    l̄           = mean(l_i)                                   (Eq. 15)
    S           = sqrt(Σ (l_i - l̄)² / (n - 1))                 (Eq. 16)
    RP          = l̄ ± 3S                                      (Eq. 14)

ISO 9283's orientation repeatability (±3 S of the attained orientation) is reported too.

Test points: the paper's six points are 1 mm apart but it does not print where; here
(SPEC §7, our choice) ``P_k = (k - 1, 0) mm, phi = 0``, k = 1..6, on the X axis from
the home pose. Another robot's points (:func:`iso_points`) are spaced in proportion to its
calibration square: ``(k - 1) × calibration_half_width_mm / 60 mm`` (the paper's: exactly 1 mm). The paper measured them with a Keyence LK-H050 laser displacement
sensor (0.025 µm repeatability), not the tracker: :func:`keyence_sensor` models it as a
two-axis instrument with that noise.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from tqdm import tqdm

from fourrrr.console import bar_disabled
from fourrrr.errors import InputError
from fourrrr.measure import LaserTracker, pose_from_points
from fourrrr.measure.tracker import PointReader
from fourrrr.model.description import DEFAULT_ROBOT, RobotDescription, Workspace, expect_robot
from fourrrr.model.geometry import Geometry
from fourrrr.model.kinematics import inverse

FloatArray = npt.NDArray[np.float64]

#: Names of the ISO 9283 test points.
ISO_POINT_NAMES: tuple[str, ...] = tuple(f"P{k}" for k in range(1, 7))
#: The paper's ISO 9283 point spacing, 1 mm, over its calibration square of half width
#: ``PAPER_CALIBRATION_HALF_WIDTH_MM`` (60 mm); another robot's points are spaced in proportion [mm].
ISO_SPACING_MM = 1.0
PAPER_CALIBRATION_HALF_WIDTH_MM = Workspace().calibration_half_width_mm  # [mm]


def iso_points(robot: RobotDescription = DEFAULT_ROBOT) -> FloatArray:
    """The ISO 9283 test points P1..P6 of ``robot`` (default: the paper's 4RRR): ``((k - 1) s, 0, 0)``,
    k = 1..6, on the X axis from home, with the spacing s = ``ISO_SPACING_MM`` × the robot's
    calibration half width / ``PAPER_CALIBRATION_HALF_WIDTH_MM`` (the paper's: exactly 1 mm); shape (6, 3)
    [mm, mm, rad], read-only."""
    half = expect_robot(robot, "iso_points").workspace.calibration_half_width_mm
    spacing = ISO_SPACING_MM * (half / PAPER_CALIBRATION_HALF_WIDTH_MM)
    pts = np.array([[float(k) * spacing, 0.0, 0.0] for k in range(len(ISO_POINT_NAMES))])
    pts.setflags(write=False)
    return pts


#: The paper's test points P1..P6: (k - 1, 0) mm, phi = 0, 1 mm apart; shape (6, 3) [mm, mm, rad].
ISO_POINTS: FloatArray = iso_points()

#: The paper's Table III: point -> (l̄ [mm], 3S [mm]).
PAPER_TABLE_III: dict[str, tuple[float, float]] = {
    "P1": (0.0017, 0.0072),
    "P2": (0.0030, 0.0116),
    "P3": (0.0033, 0.0114),
    "P4": (0.0039, 0.0114),
    "P5": (0.0040, 0.0146),
    "P6": (0.0031, 0.0117),
}

#: Keyence LK-H050 repeatability (the paper's instrument for Table III) [mm].
KEYENCE_SIGMA_MM = 0.025e-3


def keyence_sensor(seed=0) -> LaserTracker:
    """The paper's repeatability instrument, modelled as a two-axis sensor of 0.025 µm noise."""
    return LaserTracker(KEYENCE_SIGMA_MM, KEYENCE_SIGMA_MM, seed=seed)


def rp_stats(positions_mm: npt.ArrayLike) -> tuple[float, float]:
    """Eqs. 15–16 for one point: attained positions (n, 2) [mm] -> (l̄ [mm], S [mm]); n >= 2."""
    p = np.asarray(positions_mm, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 2:
        raise InputError(f"positions_mm: expected shape (n >= 2, 2), got {p.shape}")
    bary = p.mean(axis=0)
    d = p - bary
    dist = np.hypot(d[:, 0], d[:, 1])
    return float(dist.mean()), float(dist.std(ddof=1))


@dataclass(frozen=True)
class RepeatabilityResult:
    """Outcome of :func:`iso9283`.

    names: point names. points: commanded targets (k, 3) [mm, mm, rad]. attained_mm:
    measured positions (k, cycles, 2) [mm]. attained_phi_rad: measured orientations
    (k, cycles) [rad]. l_bar_mm, s_mm: Eqs. 15–16 per point (k,) [mm].
    """

    names: tuple[str, ...]
    points: FloatArray
    attained_mm: FloatArray
    attained_phi_rad: FloatArray
    l_bar_mm: FloatArray
    s_mm: FloatArray

    @property
    def cycles(self) -> int:
        return int(self.attained_mm.shape[1])

    @property
    def three_s_mm(self) -> FloatArray:
        """3S per point (k,) [mm]; RP = l̄ ± 3S."""
        return 3.0 * self.s_mm

    @property
    def rp_phi_deg(self) -> FloatArray:
        """ISO 9283 orientation repeatability ±3 S_phi per point (k,) [deg]."""
        dev = (self.attained_phi_rad - self.points[:, 2:3] + np.pi) % (2 * np.pi) - np.pi
        return np.degrees(3.0 * dev.std(axis=1, ddof=1))

    @property
    def mean_error_mm(self) -> FloatArray:
        """Barycentre minus target per point (k, 2) [mm] (ISO 9283's pose accuracy)."""
        return self.attained_mm.mean(axis=1) - self.points[:, :2]

    def format_table(self, paper: bool = True) -> str:
        """A Table III-like text table: test point | RP (mm) [| paper's RP (mm)]."""
        head = f"{'Test point':<11}{'RP (mm), this robot':>22}"
        if paper:
            head += f"{'RP (mm), paper':>20}"
        head += f"{'RP_phi (deg)':>15}"
        lines = [f"ISO 9283 repeatability, {self.cycles} cycles P{len(self.names)} -> P1", head, "-" * len(head)]
        for j, name in enumerate(self.names):
            ours = f"{self.l_bar_mm[j]:.4f} ± {self.three_s_mm[j]:.4f}"
            row = f"{name:<11}{ours:>22}"
            if paper:
                ref = PAPER_TABLE_III.get(name)
                row += f"{(f'{ref[0]:.4f} ± {ref[1]:.4f}' if ref else '-'):>20}"
            phi_text = "not read" if not np.isfinite(self.rp_phi_deg[j]) else "± " + format(self.rp_phi_deg[j], ".5f")
            row += f"{phi_text:>15}"
            lines.append(row)
        return "\n".join(lines)


def iso9283(
    robot,
    tracker: PointReader,
    cycles: int = 30,
    points: npt.ArrayLike | None = None,
    *,
    names: tuple[str, ...] | None = None,
    model_geometry: Geometry | None = None,
    mode: int = 1,
    progress: bool = True,
) -> RepeatabilityResult:
    """ISO 9283 pose repeatability of ``robot`` measured by ``tracker`` (see module doc).

    points: (k, 3) [mm, mm, rad], visited in reverse order (P_k first) in every cycle; default
    the :func:`iso_points` of the model's robot (the paper's: :data:`ISO_POINTS`). The robot
    commands the inverse kinematics of ``model_geometry`` (default: the nominal geometry of its
    own robot, ``robot.geometry.robot``).
    """
    if int(cycles) != cycles or cycles < 2:
        raise InputError(f"cycles must be an integer >= 2, got {cycles}")
    cycles = int(cycles)
    model = Geometry.nominal(robot.geometry.robot) if model_geometry is None else model_geometry
    pts = np.atleast_2d(np.asarray(iso_points(model.robot) if points is None else points, dtype=np.float64))
    if pts.ndim != 2 or pts.shape[1] != 3 or not np.all(np.isfinite(pts)):
        raise InputError(f"points: expected finite shape (k, 3) [mm, mm, rad], got {pts.shape}")
    k = pts.shape[0]
    if names is None:
        names = tuple(f"P{j + 1}" for j in range(k))
    if len(names) != k:
        raise InputError(f"names: {len(names)} names for {k} points")
    cmds = np.atleast_2d(inverse(model, pts, mode=mode))
    m1 = np.empty((k, cycles, 2))
    m2 = np.empty((k, cycles, 2))
    for c in tqdm(
        range(cycles), desc="ISO 9283", unit="cycle", file=sys.stderr, disable=bar_disabled(progress), leave=False
    ):
        for j in range(k - 1, -1, -1):
            pose = robot.move(cmds[j])
            m1[j, c], m2[j, c] = tracker.measure(pose)
    phi = pose_from_points(m1.reshape(-1, 2), m2.reshape(-1, 2))[:, 2].reshape(k, cycles)
    stats = np.array([rp_stats(m1[j]) for j in range(k)])
    return RepeatabilityResult(
        names=tuple(names), points=pts, attained_mm=m1, attained_phi_rad=phi, l_bar_mm=stats[:, 0], s_mm=stats[:, 1]
    )
