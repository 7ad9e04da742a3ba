"""The measurement CSV files (SPEC §10): readers, writers and the plausibility check of a row.

A robot of n chains (SPEC §11) has the n angle columns ``alpha1_deg..alphan_deg``
(:func:`alpha_columns_deg`); a reader given the robot (default: the paper's 4RRR) refuses a file
whose angle columns are of another count with one line naming the header it expected.

Files are written atomically (a temporary file in the same folder, then ``os.replace``) and read
strictly: a malformed file raises :class:`CSVFormatError` naming the data row (1-based), the file
line and the column at fault. The table format itself (the header, the cells, exact degree text) is
:mod:`fourrrr.measure.csv_table`; this module adds what a row must be to be one pose of the robot,
and ``read_csv(write_csv(m))`` reproduces every array bit for bit.

A measurement file may measure a target several times (one row per repeat, each with its own
readings: :meth:`Measurements.repeatability`); a row equal to another in every column is a copy and
refused. Targets and commands files refuse a repeated target.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt

from fourrrr.errors import CSVFormatError, InputError
from fourrrr.measure.campaign import Measurements
from fourrrr.measure.csv_table import parse_table, write_table
from fourrrr.model.description import DEFAULT_ROBOT, MIN_CHAINS, RobotDescription, expect_robot
from fourrrr.model.geometry import Geometry
from fourrrr.model.kinematics import WorkspaceError, as_batch, inverse, wrap_angle

FloatArray = npt.NDArray[np.float64]

TARGET_COLUMNS: tuple[str, ...] = ("x_mm", "y_mm", "phi_deg")
POINT_COLUMNS: tuple[str, ...] = ("m1x_mm", "m1y_mm", "m2x_mm", "m2y_mm")


def alpha_columns_deg(n_chains: int) -> tuple[str, ...]:
    """The joint-angle columns of a robot of ``n_chains`` chains: ``alpha1_deg`` .. ``alphan_deg``."""
    return tuple(f"alpha{c}_deg" for c in range(1, n_chains + 1))


def command_columns(n_chains: int) -> tuple[str, ...]:
    """The commands CSV header: targets and the n joint angles (SPEC §10)."""
    return TARGET_COLUMNS + alpha_columns_deg(n_chains)


def measurement_columns(n_chains: int) -> tuple[str, ...]:
    """The measurement CSV header (SPEC §10) of a robot of ``n_chains`` chains, in order."""
    return command_columns(n_chains) + POINT_COLUMNS


def approach_columns_deg(n_chains: int) -> tuple[str, ...]:
    """The optional last columns of a measurement CSV: the command each pose was approached from,
    ``from_alpha1_deg`` .. ``from_alphan_deg`` (absent: every pose from home, SPEC §6)."""
    return tuple(f"from_{c}" for c in alpha_columns_deg(n_chains))


# Plausibility of a row: what no measurement of this robot can be. The robot's errors are below
# 0.5 mm and 0.3° (SPEC §5, Table V "before"), so these bounds are far outside anything real and
# only catch columns that are not of one pose (swapped, wrong unit, another robot, a typo).
MAX_COMMAND_DEVIATION_DEG = 5.0  # commanded alpha_n vs the nominal inverse kinematics of the row's target [deg]
MAX_JOINT_ANGLE_DEG = 720.0  # |alpha_n| of a command: two turns either way (1e300 is no servo angle) [deg]
MAX_MEASURED_DEVIATION_MM = 25.0  # measured platform centre O1' vs the row's target [mm]
MAX_MEASURED_DEVIATION_DEG = 5.0  # measured orientation (O2' - O1') vs the row's target phi [deg]
MIN_POINT_SEPARATION_MM = 1.0  # O1'-O2' closer than this: tracker noise swamps the orientation [mm]


def read_table(
    path: str | os.PathLike,
    columns: Sequence[str],
    min_rows: int,
    robot: RobotDescription,
    to_base: Callable[[FloatArray], FloatArray] | None = None,
    optional: Sequence[str] = (),
) -> FloatArray:
    """Parse a CSV with exactly ``columns`` (or ``columns`` then ``optional``; :func:`parse_table`);
    angles (``*_deg``) come back in rad. Shape (n, len(columns)) (or with the optional ones). Every row
    is checked for plausibility against ``robot`` (:func:`_check_rows`); ``to_base`` maps targets given
    in another frame (an instrument's) to the base-frame poses whose reach is checked."""
    table, lines, found = parse_table(path, columns, min_rows, robot, optional)
    _check_rows(table, found, path, lines, robot, to_base)
    return table


def _check_rows(
    table: FloatArray,
    columns: Sequence[str],
    path: str | os.PathLike,
    lines: Sequence[int],
    robot: RobotDescription,
    to_base: Callable[[FloatArray], FloatArray] | None = None,
) -> None:
    """Refuse the first row (1-based, with its file line) that no pose of ``robot`` can give:
    a target out of the robot's reach (or |phi| > 180°), a command far from the target's inverse kinematics,
    measured points far from the target or too close together to give an orientation."""

    def fail(i: int, column: str, message: str) -> None:
        raise CSVFormatError(message, path=path, row=i + 1, line=lines[i], column=column)

    targets = table[:, :3]
    turned = np.flatnonzero(np.abs(targets[:, 2]) > math.pi)
    if turned.size:
        i = int(turned[0])
        fail(i, "phi_deg", f"phi_deg = {math.degrees(targets[i, 2]):g} is outside -180 .. 180")
    try:
        nominal = inverse(Geometry.nominal(robot), targets if to_base is None else to_base(targets))
    except WorkspaceError as exc:
        assert exc.index is not None
        fail(exc.index, "x_mm,y_mm,phi_deg", f"the target is out of reach of chain {exc.chain} of robot {robot.name!r}")
    angles = alpha_columns_deg(robot.n_chains)
    if len(columns) > 3 and columns[3] == angles[0]:
        with np.errstate(over="ignore"):  # 1e308 rad in degrees is inf: no joint angle either way
            huge = np.argwhere(np.abs(np.degrees(table[:, 3 : 3 + robot.n_chains])) > MAX_JOINT_ANGLE_DEG)
        if huge.size:  # before wrapping: a wrapped 1e300 is any angle, and could pass the check below
            i, n = (int(v) for v in huge[0])
            fail(
                i,
                angles[n],
                f"{angles[n]} = {math.degrees(table[i, 3 + n]):g} is no joint angle (|α| ≤ {MAX_JOINT_ANGLE_DEG:g}°)",
            )
        dev = np.degrees(np.abs(wrap_angle(table[:, 3 : 3 + robot.n_chains] - nominal)))
        bad = np.argwhere(dev > MAX_COMMAND_DEVIATION_DEG)
        if bad.size:
            i, n = (int(v) for v in bad[0])
            fail(
                i,
                angles[n],
                f"{angles[n]} = {math.degrees(table[i, 3 + n]):g} is "
                f"{dev[i, n]:.3g}° from the nominal inverse kinematics of the row's target "
                f"({math.degrees(nominal[i, n]):.6g}°); more than {MAX_COMMAND_DEVIATION_DEG:g}° means the "
                f"columns are not of one pose",
            )
    if POINT_COLUMNS[0] in columns:
        j = list(columns).index(POINT_COLUMNS[0])
        m1, m2 = table[:, j : j + 2], table[:, j + 2 : j + 4]
        off = m1 - targets[:, :2]
        far = np.flatnonzero(np.hypot(off[:, 0], off[:, 1]) > MAX_MEASURED_DEVIATION_MM)
        if far.size:
            i = int(far[0])
            col = "m1x_mm" if abs(off[i, 0]) >= abs(off[i, 1]) else "m1y_mm"
            fail(
                i,
                col,
                f"the measured centre ({m1[i, 0]:g}, {m1[i, 1]:g}) mm is "
                f"{math.hypot(*off[i]):.4g} mm from the target, more than {MAX_MEASURED_DEVIATION_MM:g} mm",
            )
        d = m2 - m1
        sep = np.hypot(d[:, 0], d[:, 1])
        close = np.flatnonzero(sep < MIN_POINT_SEPARATION_MM)
        if close.size:
            i = int(close[0])
            fail(
                i,
                "m2x_mm",
                f"O2' is {sep[i]:.3g} mm from O1', less than {MIN_POINT_SEPARATION_MM:g} mm: "
                f"no orientation can be measured",
            )
        dphi = np.degrees(np.abs(wrap_angle(np.arctan2(d[:, 1], d[:, 0]) - table[:, 2])))
        turned = np.flatnonzero(dphi > MAX_MEASURED_DEVIATION_DEG)
        if turned.size:
            i = int(turned[0])
            fail(
                i,
                "m2x_mm",
                f"the measured orientation is {dphi[i]:.3g}° from the target's phi, more than "
                f"{MAX_MEASURED_DEVIATION_DEG:g}° (O2' must lie on the platform's X' axis)",
            )


def write_csv(path: str | os.PathLike, measurements: Measurements) -> None:
    """Write a measurement CSV (SPEC §10 header, one angle column per chain) atomically, with the
    approach columns (:func:`approach_columns_deg`) where the campaign records them;
    ``true_poses`` is not written."""
    m = measurements
    columns = measurement_columns(m.n_chains)
    parts = [m.targets, m.alpha_cmd, m.m1, m.m2]
    if m.approach_cmd is not None:
        columns, parts = columns + approach_columns_deg(m.n_chains), [*parts, m.approach_cmd]
    write_table(path, columns, np.column_stack(parts), "measurements")


def read_csv(path: str | os.PathLike, robot: RobotDescription = DEFAULT_ROBOT, min_rows: int = 1) -> Measurements:
    """Read a measurement CSV of ``robot`` (default the paper's 4RRR); :class:`CSVFormatError` on
    anything malformed (see module doc)."""
    desc = expect_robot(robot, "read_csv")
    n = desc.n_chains
    t = read_table(path, measurement_columns(n), min_rows, desc, optional=approach_columns_deg(n))
    t, approach = split_approach(t, 7 + n, n, path)
    return Measurements(
        targets=t[:, 0:3],
        alpha_cmd=t[:, 3 : 3 + n],
        m1=t[:, 3 + n : 5 + n],
        m2=t[:, 5 + n : 7 + n],
        approach_cmd=approach,
    )


def split_approach(
    table: FloatArray, width: int, n_chains: int, path: str | os.PathLike
) -> tuple[FloatArray, FloatArray | None]:
    """A read table (m, width) or (m, width + n) as (its first ``width`` columns, the approach columns
    (m, n) [rad] or None), each approach angle checked as a command's is (|α| at most two turns)."""
    if table.shape[1] == width:
        return table, None
    approach = table[:, width:]
    with np.errstate(over="ignore"):  # 1e308 rad in degrees is inf: no joint angle either way
        huge = np.argwhere(~(np.abs(np.degrees(approach)) <= MAX_JOINT_ANGLE_DEG))
    if huge.size:
        i, c = (int(v) for v in huge[0])
        col = approach_columns_deg(n_chains)[c]
        raise CSVFormatError(
            f"{col} = {math.degrees(approach[i, c]):g} is no joint angle (|α| ≤ {MAX_JOINT_ANGLE_DEG:g}°)",
            path=path,
            row=i + 1,
            column=col,
        )
    return table[:, :width], approach


def write_targets_csv(path: str | os.PathLike, targets: npt.ArrayLike) -> None:
    """Write target poses (n, 3) [mm, mm, rad] as ``x_mm,y_mm,phi_deg`` atomically."""
    t, _ = as_batch(targets, 3, "targets", finite=False)
    write_table(path, TARGET_COLUMNS, t, "targets")


def read_targets_csv(
    path: str | os.PathLike,
    robot: RobotDescription = DEFAULT_ROBOT,
    min_rows: int = 1,
    to_base: Callable[[FloatArray], FloatArray] | None = None,
) -> FloatArray:
    """Read a targets CSV, every target in reach of ``robot`` (default the paper's); returns (n, 3) [mm,
    mm, rad]. ``to_base``: the map of targets given in an instrument's frame to base-frame poses (the
    reach is checked there; the targets come back as the file gives them)."""
    return read_table(path, TARGET_COLUMNS, min_rows, expect_robot(robot, "read_targets_csv"), to_base)


def write_commands_csv(path: str | os.PathLike, targets: npt.ArrayLike, alpha_cmd: npt.ArrayLike) -> None:
    """Write targets (m, 3) [mm, mm, rad] and their commands (m, n) [rad] for n chains as
    ``x_mm,y_mm,phi_deg,alpha1_deg..alphan_deg`` atomically."""
    t, _ = as_batch(targets, 3, "targets", finite=False)
    width = np.shape(alpha_cmd)[-1] if np.ndim(alpha_cmd) in (1, 2) else -1
    if width < MIN_CHAINS:
        raise InputError(
            f"alpha_cmd: expected shape (n,) or (m, n), one angle per chain (n >= {MIN_CHAINS}), got "
            f"{np.shape(alpha_cmd)}; nothing written"
        )
    a, _ = as_batch(alpha_cmd, width, "alpha_cmd", finite=False)
    if a.shape[0] != t.shape[0]:
        raise InputError(f"alpha_cmd: {a.shape[0]} rows, targets has {t.shape[0]}; nothing written")
    write_table(path, command_columns(width), np.column_stack([t, a]), "commands")


def read_commands_csv(
    path: str | os.PathLike, robot: RobotDescription = DEFAULT_ROBOT, min_rows: int = 1
) -> tuple[FloatArray, FloatArray]:
    """Read a commands CSV of ``robot`` (default the paper's); returns targets (m, 3) [mm, mm, rad]
    and alpha_cmd (m, n) [rad]."""
    desc = expect_robot(robot, "read_commands_csv")
    t = read_table(path, command_columns(desc.n_chains), min_rows, desc)
    return t[:, :3].copy(), t[:, 3:].copy()
