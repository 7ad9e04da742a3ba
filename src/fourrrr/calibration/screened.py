"""The identification a calibration trusts: the outlier test first (:func:`screen_outliers`), then
the fit on the rows it keeps (:func:`identify_screened`).

The test itself is ``outliers`` (every pose against the geometric fit of the others) and
``repeat_screen`` (a target measured several times, each row against its own repeats).
"""

from __future__ import annotations

from dataclasses import replace

import numpy.typing as npt

from fourrrr.calibration.identification import MAX_ITER, Identification, as_arrays, check_command_width, identify
from fourrrr.calibration.outlier_screen import OutlierScreen
from fourrrr.calibration.pose_count import check_pose_count
from fourrrr.calibration.repeat_screen import screen_repeated
from fourrrr.determinism import single_threaded
from fourrrr.model.geometry import Geometry


@single_threaded
def screen_outliers(
    targets: npt.ArrayLike,
    alpha_cmd: npt.ArrayLike,
    measured: npt.ArrayLike,
    nominal: Geometry | None = None,
    max_iter: int = MAX_ITER,
    points: tuple[npt.ArrayLike, npt.ArrayLike] | None = None,
    sigma: npt.ArrayLike | None = None,
) -> OutlierScreen:
    """Test every measured pose against the geometric fit (method "ours") of the others.

    Per row, the pose residual (δx, δy, δφ) against the fit of the other rows, standardised by its
    own covariance (a pose's leverage in the plan) and by a robust residual scale per DOF: the
    larger of the tracker noise ``POSE_SIGMA`` and the median absolute standardised residual
    (× ``MAD_TO_SIGMA``), which takes in the unmodelled errors a real robot leaves (the paper
    robot's: ~50-190 µm after a geometric fit, 50-180 times the tracker's 1 µm). The rows are judged
    against a core fit: one at a time, the worst row beyond the Gaussian Bonferroni bound leaves the
    fit and the fit is repeated (linear about the nominal model first, so that a gross outlier cannot
    steer the nonlinear fit), so that no wrong row can pull the fit and hide itself or swell the
    others' residuals. A row whose largest standardised residual against the core fit exceeds
    :func:`outlier_threshold` (that bound times ``OUTLIER_MARGIN``) is an outlier; every other row
    comes back for the final fit. targets, alpha_cmd, measured, nominal as :func:`identify`. points: the
    measured tracker points (m1, m2), (n, 2) each [mm], if known: then a row whose two points are not
    the platform's fixed distance apart (robust scale, never below the tracker noise, same bound) is
    an outlier too, whatever its pose (at phi = 0 a wrong m2x_mm leaves the pose unchanged), and the
    messages say how far each point is off. A target measured several times is judged as one pose
    (the median of its rows), and each of its rows against its other repeats (at least
    ``REPEAT_MIN_SIZE`` rows): see :func:`fourrrr.calibration.repeat_screen.screen_repeated` and ``OutlierScreen.slips``. Raises :class:`CalibrationError` when the final fit does
    not converge, or when so many rows disagree that fewer poses than a fit needs would be left.
    """
    base = nominal if nominal is not None else Geometry.nominal()
    t, a, m = as_arrays(targets, alpha_cmd, measured)
    check_command_width(a, base)
    check_pose_count(t, "ours", base)
    return screen_repeated(base, t, a, m, max_iter, points, sigma)[0]


@single_threaded
def identify_screened(
    targets: npt.ArrayLike,
    alpha_cmd: npt.ArrayLike,
    measured: npt.ArrayLike,
    method: str = "ours",
    nominal: Geometry | None = None,
    *,
    drop_outliers: bool = False,
    points: tuple[npt.ArrayLike, npt.ArrayLike] | None = None,
    sigma: npt.ArrayLike | None = None,
) -> Identification:
    """:func:`identify` after the outlier test (:func:`screen_outliers`), the identification a
    calibration trusts. Outliers raise :class:`OutlierError` naming them; with ``drop_outliers`` they
    are left out of the fit and ``screen.dropped`` names them (``screen.kept``: the rows it used).
    targets, alpha_cmd, measured, points as :func:`screen_outliers`; method ``"paper"`` or ``"ours"``;
    sigma: the pose σ (3,) of the campaign's instrument (None: the paper's tracker).
    """
    base = nominal if nominal is not None else Geometry.nominal()
    targets, alpha_cmd, measured = as_arrays(targets, alpha_cmd, measured)
    check_command_width(alpha_cmd, base)
    check_pose_count(targets, method, base)
    screen, fit = screen_repeated(base, targets, alpha_cmd, measured, MAX_ITER, points, sigma)
    if screen.dropped and not drop_outliers:
        raise screen.error(targets)
    if screen.dropped or screen.slips:
        keep = screen.kept
        targets, alpha_cmd, measured = targets[keep], alpha_cmd[keep], measured[keep]
    # the screen's last fit is method "ours" on exactly these rows: the same numbers as identify's
    ident = (
        fit.identification if method == "ours" else identify(targets, alpha_cmd, measured, method, nominal, sigma=sigma)
    )
    return replace(ident, screen=screen)
