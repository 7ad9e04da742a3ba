"""Calibration: the compensator of a method from one campaign (identification, then compensation)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from fourrrr.calibration import COMPENSATION_METHODS, check_pose_count, identify_screened
from fourrrr.calibration.identification import GEOMETRIC_IDW_METHOD, Identification
from fourrrr.compensation.geometric import GeometricCompensator
from fourrrr.compensation.idw import IDWCompensator
from fourrrr.determinism import single_threaded
from fourrrr.errors import InputError
from fourrrr.model import forward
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
) -> tuple[GeometricCompensator | IDWCompensator, Identification]:
    """Identify and build the compensator of a method: ``paper`` (the paper's linear
    identification + IDW), ``geometric`` (ours) or ``geometric+idw`` (ours + IDW).

    targets (n, 3) [mm, mm, rad], alpha_cmd (n, 4) [rad], measured (n, 3) [mm, mm, rad] as
    ``calibration.identify``. Every row is first tested against the others
    (``calibration.screen_outliers``). Outliers raise :class:`OutlierError` naming them; with
    ``drop_outliers`` they are left out, the fit (and the IDW) uses the other rows, and
    ``identification.screen.dropped`` names them. points: the measured tracker points (m1, m2),
    (n, 2) each [mm], if known. Raises :class:`CalibrationError` for fewer poses than
    ``calibration.minimum_poses`` or a fit that does not converge.

    Returns (compensator, identification).
    """
    try:
        ident_method, with_idw = COMPENSATION_METHODS[method]
    except KeyError:
        raise InputError(f"method must be one of {', '.join(COMPENSATION_METHODS)}, got {method!r}") from None
    targets, alpha_cmd, measured = (np.asarray(a, dtype=np.float64) for a in (targets, alpha_cmd, measured))
    check_pose_count(targets, method)
    ident = identify_screened(
        targets, alpha_cmd, measured, ident_method, nominal, drop_outliers=drop_outliers, points=points
    )
    comp = GeometricCompensator(ident.geometry)
    if not with_idw:
        return comp, ident
    assert ident.screen is not None
    if ident.screen.dropped:
        alpha_cmd, measured = alpha_cmd[ident.screen.kept], measured[ident.screen.kept]
    # The residual is keyed by the pose the calibrated model expects for the commands sent:
    # commanding the model's IK for x then lands at x + residual(x).
    predicted = forward(ident.geometry, alpha_cmd, initial=measured)
    return IDWCompensator(comp, predicted, measured - predicted), ident
