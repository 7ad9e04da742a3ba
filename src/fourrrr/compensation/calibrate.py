"""Calibration: the compensator of a method from one campaign (identification, then compensation)."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import numpy.typing as npt

from fourrrr.calibration import COMPENSATION_METHODS, check_pose_count, identify_screened
from fourrrr.calibration.identification import GEOMETRIC_IDW_METHOD
from fourrrr.calibration.registration import Registration, register
from fourrrr.compensation.framed import FramedCompensator
from fourrrr.compensation.geometric import GeometricCompensator
from fourrrr.compensation.idw import IDWCompensator
from fourrrr.determinism import single_threaded
from fourrrr.errors import CalibrationError, InputError
from fourrrr.measure.campaign import Measurements
from fourrrr.measure.files import MAX_MEASURED_DEVIATION_DEG, MAX_MEASURED_DEVIATION_MM
from fourrrr.measure.instrument import DEFAULT_INSTRUMENT, Instrument
from fourrrr.measure.readings import Readings
from fourrrr.measure.setup import pose_sigma
from fourrrr.model import forward
from fourrrr.model.description import DEFAULT_ROBOT
from fourrrr.model.geometry import Geometry


@single_threaded
def calibrate(
    targets: npt.NDArray[np.float64],
    alpha_cmd: npt.NDArray[np.float64],
    measured: npt.NDArray[np.float64],
    method: str = GEOMETRIC_IDW_METHOD,
    nominal: Geometry | None = None,
    *,
    drop_outliers: bool = False,
    points: tuple[npt.ArrayLike, npt.ArrayLike] | None = None,
    sigma: npt.ArrayLike | None = None,
) -> GeometricCompensator | IDWCompensator:
    """Identify and build the compensator of a method: ``paper`` (the paper's linear
    identification + IDW), ``geometric`` (ours) or ``geometric+idw`` (ours + IDW).

    nominal: the nominal geometry of the robot measured, which it carries (default: the paper's 4RRR).
    targets (m, 3) [mm, mm, rad], alpha_cmd (m, n) [rad] (n the robot's chains), measured (m, 3)
    [mm, mm, rad] as ``calibration.identify``. Every row is first tested against the others
    (``calibration.screen_outliers``). Outliers raise :class:`OutlierError` naming them; with
    ``drop_outliers`` they are left out, the fit (and the IDW) uses the other rows, and
    ``identification.screen.dropped`` names them. points: the measured tracker points (m1, m2),
    (n, 2) each [mm], if known. Raises :class:`CalibrationError` for fewer poses than
    ``calibration.minimum_poses`` or a fit that does not converge. sigma: the σ (3,) [mm, mm, rad] of
    one measured pose, which every fit weighs by (``Measurements.sigma``; None: the paper's tracker);
    a DOF of σ = inf is not measured, and the IDW interpolates no residual of it.

    Returns the compensator, built whole: its ``identification`` is the fit it came from.
    """
    try:
        ident_method, with_idw = COMPENSATION_METHODS[method]
    except KeyError:
        raise InputError(f"method must be one of {', '.join(COMPENSATION_METHODS)}, got {method!r}") from None
    targets, alpha_cmd, measured = (np.asarray(a, dtype=np.float64) for a in (targets, alpha_cmd, measured))
    desc = nominal.robot if nominal is not None else DEFAULT_ROBOT
    if alpha_cmd.ndim == 2 and alpha_cmd.shape[1] != desc.n_chains:
        raise InputError(
            f"alpha_cmd: {alpha_cmd.shape[1]} joint angles per pose, robot {desc.name!r} has {desc.n_chains} chains"
        )
    check_pose_count(targets, method, desc)
    ident = identify_screened(
        targets, alpha_cmd, measured, ident_method, nominal, drop_outliers=drop_outliers, points=points, sigma=sigma
    )
    comp = GeometricCompensator(ident.geometry, identification=ident)
    if not with_idw:
        return comp
    assert ident.screen is not None
    if not np.all(ident.screen.kept):  # rows dropped as outliers, or slips among a target's repeats
        alpha_cmd, measured = alpha_cmd[ident.screen.kept], measured[ident.screen.kept]
    # The residual is keyed by the pose the calibrated model expects for the commands sent:
    # commanding the model's IK for x then lands at x + residual(x).
    predicted = forward(ident.geometry, alpha_cmd, initial=measured)
    residuals = measured - predicted
    if sigma is not None:  # what the instrument does not read has no residual to interpolate
        residuals[:, ~np.isfinite(np.asarray(sigma, dtype=np.float64))] = 0.0
    return IDWCompensator(comp, predicted, residuals)


def registered_measurements(readings: Readings, nominal: Geometry) -> tuple[Measurements, Registration | None]:
    """An instrument's readings as base-frame measurements for every method to fit, and the registration
    that brought them there (None for the paper's layout, whose points are the base frame's). A row
    whose registered pose is far from its target (``MAX_MEASURED_DEVIATION_MM``, ``_DEG``: no pose of the
    robot) is a :class:`CalibrationError` naming it."""
    if readings.instrument.paper_layout:
        m = readings.as_measurements()
        return replace(m, sigma=pose_sigma(readings.instrument)), None
    reg = register(readings, nominal)
    m = reg.measurements(readings, nominal)
    e = m.errors
    dist = np.hypot(e[:, 0], e[:, 1])
    bad = np.flatnonzero(
        (dist > MAX_MEASURED_DEVIATION_MM) | (np.degrees(np.abs(e[:, 2])) > MAX_MEASURED_DEVIATION_DEG)
    )
    if bad.size:
        i = int(bad[0])
        raise CalibrationError(
            f"row {i + 1}: registered in the base frame, the measured pose is {dist[i]:.4g} mm and "
            f"{np.degrees(e[i, 2]):.3g}° from its target, more than {MAX_MEASURED_DEVIATION_MM:g} mm or "
            f"{MAX_MEASURED_DEVIATION_DEG:g}°: not a pose of this robot"
        )
    return m, reg


def framed(comp: Any, instrument: Instrument, registration: Registration | None) -> Any:
    """``comp`` as the compensator of ``instrument``'s frame (itself for the paper's tracker)."""
    if instrument == DEFAULT_INSTRUMENT and registration is None:
        return comp
    return FramedCompensator(comp, instrument, registration)
