"""What an instrument read (SPEC §12): a campaign's targets, commands and K measured points per pose
in the instrument's frame, its measurement CSV, and the simulated campaign that produces it.

The CSV is SPEC §10's with the point columns of the instrument
(:func:`~fourrrr.measure.instrument.point_columns`): ``x_mm,y_mm,phi_deg`` the target sent to the
controller (base frame), ``alpha1_deg..alphan_deg`` the commands, then ``p1x_mm,p1y_mm,..,pKx_mm,
pKy_mm`` (``m1x_mm..m2y_mm`` for the paper's layout, whose files are those of today). The points of
an instrument-frame file are checked against the targets only after the frame is registered
(:mod:`fourrrr.calibration.registration`): before, a point metres from its target is normal.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from fourrrr.errors import CSVFormatError, InputError
from fourrrr.measure.campaign import (
    Measurements,
    approach_commands,
    campaign_commands,
    checked_approach,
    freeze_fields,
    move_and_read,
)
from fourrrr.measure.files import approach_columns_deg, command_columns, read_table, split_approach, write_table
from fourrrr.measure.instrument import DEFAULT_INSTRUMENT, Instrument, expect_instrument, point_columns
from fourrrr.measure.setup import SimulatedInstrument
from fourrrr.model.description import DEFAULT_ROBOT, RobotDescription, expect_robot
from fourrrr.model.geometry import Geometry
from fourrrr.model.kinematics import alpha_columns, as_batch

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Readings:
    """A campaign as ``instrument`` read it. targets (m, 3) [mm, mm, rad] base frame, alpha_cmd (m, n)
    [rad], points (m, K, 2) [mm] in the instrument's frame, true_poses (m, 3) where a simulated robot
    really was (None for a lab's data), approach_cmd (m, n) [rad] where each pose was approached from
    (None: from home; :class:`~fourrrr.measure.Measurements`)."""

    targets: FloatArray
    alpha_cmd: FloatArray
    points: FloatArray
    instrument: Instrument = DEFAULT_INSTRUMENT
    true_poses: FloatArray | None = None
    approach_cmd: FloatArray | None = None

    def __post_init__(self) -> None:
        inst = expect_instrument(self.instrument, "Readings")
        t, _ = as_batch(self.targets, 3, "targets")
        n = t.shape[0]
        nc = np.shape(self.alpha_cmd)[-1] if np.ndim(self.alpha_cmd) == 2 else -1
        a, _ = as_batch(self.alpha_cmd, nc, "alpha_cmd", columns=alpha_columns(max(nc, 1)))
        pts = np.asarray(self.points, dtype=np.float64)
        if pts.shape != (n, inst.n_points, 2):
            raise InputError(
                f"points: shape {pts.shape}, expected ({n}, {inst.n_points}, 2) for the {inst.n_points} points of "
                f"instrument {inst.name!r}"
            )
        if not np.all(np.isfinite(pts)):
            i = int(np.argwhere(~np.isfinite(pts))[0][0])
            raise InputError(f"points: row {i + 1} is not finite")
        fields = {"targets": t, "alpha_cmd": a, "points": pts}
        if self.approach_cmd is not None:
            fields["approach_cmd"] = checked_approach(self.approach_cmd, nc, n)
        freeze_fields(self, fields, self.true_poses, n)

    def __len__(self) -> int:
        return int(self.targets.shape[0])

    @property
    def n_chains(self) -> int:
        return int(self.alpha_cmd.shape[1])

    def subset(self, index: npt.ArrayLike) -> Readings:
        """The rows ``index`` (an index array or boolean mask)."""
        idx = np.asarray(index)
        true = None if self.true_poses is None else self.true_poses[idx]
        approach = None if self.approach_cmd is None else self.approach_cmd[idx]
        return Readings(self.targets[idx], self.alpha_cmd[idx], self.points[idx], self.instrument, true, approach)

    def as_measurements(self) -> Measurements:
        """The readings of the paper's layout (SPEC §6 points in the base frame) as SPEC §10 measurements."""
        if not self.instrument.paper_layout:
            raise InputError(
                f"instrument {self.instrument.name!r} does not read the paper's two base-frame points: its "
                f"readings need a registration (fourrrr.calibration.register)"
            )
        return Measurements(
            self.targets, self.alpha_cmd, self.points[:, 0], self.points[:, 1], self.true_poses,
            approach_cmd=self.approach_cmd,
        )  # fmt: skip


def readings_columns(n_chains: int, instrument: Instrument) -> tuple[str, ...]:
    """The measurement CSV header of a robot of ``n_chains`` chains read with ``instrument``."""
    return command_columns(n_chains) + point_columns(instrument)


def write_readings_csv(path: str | os.PathLike, readings: Readings) -> None:
    """Write a measurement CSV with the instrument's point columns, atomically (``true_poses`` is not written)."""
    r = readings
    columns = readings_columns(r.n_chains, r.instrument)
    parts = [r.targets, r.alpha_cmd, r.points.reshape(len(r), -1)]
    if r.approach_cmd is not None:  # where each pose was approached from (absent: from home)
        columns, parts = columns + approach_columns_deg(r.n_chains), [*parts, r.approach_cmd]
    write_table(path, columns, np.column_stack(parts), "measurements")


def read_readings_csv(
    path: str | os.PathLike,
    robot: RobotDescription = DEFAULT_ROBOT,
    instrument: Instrument = DEFAULT_INSTRUMENT,
    min_rows: int = 1,
) -> Readings:
    """Read a measurement CSV of ``robot`` read with ``instrument``: its header must have that
    instrument's point columns (a file of another instrument is refused naming both);
    :class:`CSVFormatError` on anything malformed (:func:`fourrrr.measure.read_csv`'s rules)."""
    desc = expect_robot(robot, "read_readings_csv")
    inst = expect_instrument(instrument, "read_readings_csv")
    n, k = desc.n_chains, inst.n_points
    columns = readings_columns(n, inst)
    try:
        t = read_table(path, columns, min_rows, desc, optional=approach_columns_deg(n))
    except CSVFormatError as exc:
        if exc.line == 1 and exc.row is None:  # the header: say which instrument's columns were expected
            raise CSVFormatError(
                f"{exc.message}; the point columns of instrument {inst.name!r} (K = {k}) are "
                f"{','.join(point_columns(inst))}",
                path=path,
                line=1,
                column=exc.column,
            ) from None
        raise
    t, approach = split_approach(t, len(columns), n, path)
    return Readings(t[:, 0:3], t[:, 3 : 3 + n], t[:, 3 + n :].reshape(-1, k, 2), inst, approach_cmd=approach)


def run_instrument_campaign(
    robot,
    instrument: SimulatedInstrument,
    targets: npt.ArrayLike,
    commands: npt.ArrayLike | None = None,
    *,
    model_geometry: Geometry | None = None,
    return_home: bool = True,
    mode: int = 1,
    progress: bool = True,
    approach_from: npt.ArrayLike | None = None,
) -> Readings:
    """:func:`~fourrrr.measure.run_campaign` read by a simulated instrument in its setup: the same
    moves, the same rules, the readings in the instrument's frame."""
    t, cmds, home = campaign_commands(robot, targets, commands, model_geometry, mode)
    via = approach_commands(robot, t, approach_from, model_geometry, mode)
    true_poses, read, came_from = move_and_read(
        robot, cmds, home, instrument.measure_points, return_home, progress, via
    )
    points = np.concatenate(read, axis=0)
    approach = None if (return_home and via is None) else came_from
    return Readings(t, cmds, points, instrument.instrument, true_poses, approach)
