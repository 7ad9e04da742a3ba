"""The result of a campaign's outlier test (:class:`OutlierScreen`): each row's residual against the
fit of the others, its score and the bound, the rows left out, and the refusal in words.

:func:`fourrrr.calibration.screen_outliers` makes one (``outliers`` the geometric test,
``repeat_screen`` the test of repeated targets); :class:`fourrrr.calibration.Identification`
carries the one its fit used.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from fourrrr.errors import OutlierError

MAX_LISTED_ROWS = 10  # an outlier message names at most this many rows
# A row is judged against its own repeats in a group of at least this many rows: of two rows that
# disagree neither can be named (the geometric test still judges both).
REPEAT_MIN_SIZE = 3


@dataclass(frozen=True)
class OutlierScreen:
    """The outlier test of a campaign (see :func:`screen_outliers`).

    residuals: (n, 3) each row's measured pose minus the pose that the fit of the *other* rows
    predicts for its commands [mm, mm, rad] (linearised for a row in the fit, exact for a row left
    out). scale: (3,) the robust residual scale per DOF [mm, mm, rad], never below the tracker noise
    ``POSE_SIGMA``. score: (n,) each row's largest standardised pose residual [-]; threshold: the
    bound on it and on ``distance_score`` [-]. dropped: 0-based indices of the rows the fit leaves
    out, ascending. With the tracker points known: distance_score (n,) [-] and distance_offset
    (n,) [mm], how far |O2' - O1'| of each row is from the campaign's median; point_offsets (n, 2)
    [mm], how far the measured O1', O2' lie from where the fit of the other rows puts them.

    With repeated targets (see :func:`screen_outliers`): slips, 0-based indices of the rows that
    disagree with their own repeats (a servo slip, a tracker glitch) but lie within the geometric
    test's bound, left out of the fit like ``dropped`` but not refused (ascending, disjoint from it); repeat_deviation (n, 3) [mm, mm, rad], each row's deviation from
    the median of its other repeats, and repeat_score (n,) [-], its largest ratio to repeat_scale (3,)
    [mm, mm, rad] (NaN for rows of targets measured fewer than ``REPEAT_MIN_SIZE`` times);
    repeat_threshold [-], the bound on repeat_score. Without repeats all are empty or None.
    """

    residuals: npt.NDArray[np.float64]
    scale: npt.NDArray[np.float64]
    score: npt.NDArray[np.float64]
    threshold: float
    dropped: tuple[int, ...]
    distance_score: npt.NDArray[np.float64] | None = None
    distance_offset: npt.NDArray[np.float64] | None = None
    point_offsets: npt.NDArray[np.float64] | None = None
    slips: tuple[int, ...] = ()
    repeat_deviation: npt.NDArray[np.float64] | None = None
    repeat_score: npt.NDArray[np.float64] | None = None
    repeat_scale: npt.NDArray[np.float64] | None = None
    repeat_threshold: float | None = None

    @property
    def kept(self) -> npt.NDArray[np.bool_]:
        """(n,) True for the rows the fit uses (neither dropped nor slips)."""
        keep = np.ones(self.score.shape[0], dtype=bool)
        keep[list(self.dropped)] = False
        keep[list(self.slips)] = False
        return keep

    def describe_rows(self, targets: npt.NDArray[np.float64], rows: tuple[int, ...] | None = None) -> list[str]:
        """Each row (default: the dropped ones) in words, e.g. ``row 17 (x_mm=-20, y_mm=-20, phi_deg=0):
        9.932 mm from the fit of the others (δx +9.932 mm, δy -0.072 mm, δφ +0.0319°; 174× the residual
        scale), O1' (m1x_mm, m1y_mm) 9.932 mm off, O2' (m2x_mm, m2y_mm) 0.079 mm off, |O2' - O1'|
        -9.998 mm from the campaign's median``; at most ``MAX_LISTED_ROWS`` of them, then ``and N more``."""
        rows = self.dropped if rows is None else rows
        parts = []
        for i in rows[:MAX_LISTED_ROWS]:
            x, y, phi = targets[i]
            ex, ey, ephi = self.residuals[i]
            text = (
                f"row {i + 1} (x_mm={x:g}, y_mm={y:g}, phi_deg={np.degrees(phi):g}): {np.hypot(ex, ey):.3f} mm "
                f"from the fit of the others (δx {ex:+.3f} mm, δy {ey:+.3f} mm, δφ {np.degrees(ephi):+.4f}°; "
                f"{self.score[i]:.1f}× the residual scale)"
            )
            if self.point_offsets is not None and self.distance_offset is not None:
                text += (
                    f", O1' (m1x_mm, m1y_mm) {self.point_offsets[i, 0]:.3f} mm off, O2' (m2x_mm, m2y_mm) "
                    f"{self.point_offsets[i, 1]:.3f} mm off, |O2' - O1'| {self.distance_offset[i]:+.3f} mm "
                    f"from the campaign's median"
                )
            if (
                self.repeat_score is not None
                and self.repeat_deviation is not None
                and np.isfinite(self.repeat_score[i])
            ):
                dx, dy, dphi = self.repeat_deviation[i]
                text += (
                    f", {np.hypot(dx, dy) * 1e3:.1f} µm and {np.degrees(dphi):+.4f}° from the median of its other "
                    f"repeats ({self.repeat_score[i]:.1f}× the repeatability)"
                )
            parts.append(text)
        if len(rows) > MAX_LISTED_ROWS:
            parts.append(f"and {len(rows) - MAX_LISTED_ROWS} more")
        return parts

    def scale_text(self) -> str:
        """The residual scale and the bound, in words."""
        return (
            f"residual scale {self.scale[0] * 1e3:.1f} µm, {self.scale[1] * 1e3:.1f} µm, "
            f"{np.degrees(self.scale[2]):.4f}° (x, y, phi), bound {self.threshold:.2f}× that"
        )

    def error(self, targets: npt.NDArray[np.float64]) -> OutlierError:
        """The refusal of the dropped rows: one line naming each (see :meth:`describe_rows`), and what to do."""
        k = len(self.dropped)
        return OutlierError(
            f"{k} measured pose{'s' if k > 1 else ''} of {self.score.shape[0]} disagree{'' if k > 1 else 's'} with the "
            f"geometric fit of the others beyond the tracker noise and the unmodelled errors ({self.scale_text()}): "
            f"{'; '.join(self.describe_rows(targets))}; check {'these rows' if k > 1 else 'that row'}, or drop "
            f"{'them' if k > 1 else 'it'} explicitly (--drop-outliers)",
            self,
        )
