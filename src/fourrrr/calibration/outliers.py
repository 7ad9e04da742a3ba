"""The outlier test of a campaign: every measured pose against the geometric fit of the others.

``fourrrr.compensation.calibrate`` (through :func:`identify_screened`) tests every measured pose against the others before it trusts them
(:func:`screen_outliers`): the pose residual (δx, δy, δφ) of Eq. 12 against the geometric fit
of the *other* rows (a core fit that no suspect row pulls), standardised by a robust residual
scale that is never below the tracker's noise, against a Bonferroni bound over the 3n residuals
with a margin for the unmodelled (transmission) errors a real robot leaves; with the tracker
points known, also the distance of the two points, fixed on the platform. Rows beyond the bound
are refused with an :class:`OutlierError` naming them, or, with ``drop_outliers=True``, left out
of the fit. :func:`fourrrr.calibration.pose_count.minimum_poses` says how many poses a plan needs.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from statistics import NormalDist

import numpy as np
import numpy.typing as npt

from fourrrr.calibration.identification import (
    MAX_ITER,
    FitResult,
    Identification,
    Subspace,
    as_arrays,
    check_command_width,
    fit_ours,
    identify,
    lapack_svd,
    not_converged,
    rank_rtol,
)
from fourrrr.calibration.pose_count import check_pose_count, identifiable_parameters
from fourrrr.determinism import single_threaded
from fourrrr.errors import CalibrationError, OutlierError
from fourrrr.measure import (
    MAD_TO_SIGMA,
    TRACKER_OFFSET_MM,
    TRACKER_SIGMA_X_MM,
    TRACKER_SIGMA_Y_MM,
    design_blocks,
    pose_from_points,
    row_weights,
)
from fourrrr.measure.design import FIT_ROW_WEIGHTS
from fourrrr.measure.tracker import orientation_sigma_rad
from fourrrr.model import forward
from fourrrr.model.geometry import Geometry


def screen_floor(sigma: npt.ArrayLike | None = None) -> npt.NDArray[np.float64]:
    """The floor of the screen's residual scale (3,) [mm, mm, rad]: the instrument's own pose σ, or for
    None the paper's tracker's (``POSE_SIGMA``); an unmeasured DOF's is inf (its rows score 0)."""
    return POSE_SIGMA if sigma is None else np.asarray(sigma, dtype=np.float64)


#: Tracker noise of one measured pose (δx [mm], δy [mm], δφ [rad]): SPEC §6's per-axis σ, and the
#: orientation noise of Eq. 12 from the tracker's own formula.
POSE_SIGMA = np.array(
    [TRACKER_SIGMA_X_MM, TRACKER_SIGMA_Y_MM, orientation_sigma_rad(TRACKER_SIGMA_Y_MM, TRACKER_OFFSET_MM)]
)
OUTLIER_ALPHA = 1e-3  # family-wise false-alarm probability of the test, were the residuals Gaussian [-]
# The residual a geometric fit leaves on a real robot is a smooth systematic field (the reducers'
# transmission error), not Gaussian noise. The margin a clean campaign needs (its largest score
# against the Gaussian Bonferroni bound, through screen_outliers), measured with the analytic backend
# on drawn 'paper' robots: paper48 and varied-phi at most 0.98 (500 robots each), Halton 24 and 30
# poses 1.8 and 1.3 (500 each), the I-optimal optimal48 1.18 (1,000; a D-optimal plan chosen for the geometry
# alone reached 2.04, at a pose it sampled alone, e.g. (-30, -60, +2°), whose transmission error no
# other pose shows). 2.5 keeps them all in with 20 % to spare. On the embedded robot (residual scale ~60 µm and 0.06°) a 1 mm error of m1x_mm or m2x_mm
# is then caught in every row (by the points' distance), of m1y_mm in 45-47 of 48 rows; an error of
# O2' across the platform (m2y_mm, orientation only) from 1.5 mm (0.86°) on.
OUTLIER_MARGIN = 2.5
LEVERAGE_FLOOR = 1e-12  # eigenvalues of I - H below this: a direction one pose alone determines [-]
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


def outlier_threshold(n_poses: int) -> float:
    """Bound on a pose's largest standardised residual [-]: the Gaussian Bonferroni bound over the
    3 n residuals at family-wise ``OUTLIER_ALPHA`` (two-sided), times ``OUTLIER_MARGIN``.
    n = 48: 11.24; 10,000: 13.81; 1,000,000: 15.71."""
    # the lower tail, accurate for the tiny probabilities of large n (stdlib: scipy.stats costs 1.5 s to import)
    return OUTLIER_MARGIN * -NormalDist().inv_cdf(OUTLIER_ALPHA / (2 * 3 * n_poses))


def _leave_one_out(
    wr: npt.NDArray[np.float64], kept: npt.NDArray[np.bool_], sub: Subspace, a_out: npt.NDArray[np.float64]
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Each row against the fit of the others, in noise-weighted units.

    wr: (n, 3) weighted residuals of every row against the fit of the ``kept`` rows; sub: that
    fit's identifiable subspace (u: the kept rows in order); a_out: (n - k, 3, p) weighted, scaled
    Jacobian of the rows left out (p = 7 per chain). Returns e (n, 3), the measured pose minus what the fit of the
    other rows predicts (linearised), and b (n, 3), e standardised by its own covariance, whose
    components have the residual noise's spread wherever the pose sits in the plan.
    """
    n = wr.shape[0]
    m = np.empty((n, 3, 3))
    uk = sub.u.reshape(-1, 3, sub.u.shape[1])
    # A row in the fit keeps only (I - H_ii) r of its error (H the hat matrix, H_ii its 3 × 3 block):
    # e = (I - H_ii)⁻¹ r, Cov e ∝ (I - H_ii)⁻¹. A row left out: e = r, Cov e ∝ I + G_jj, its own noise
    # plus the fit's prediction error there (G_jj = a_j (AᵀA)⁺ a_jᵀ). Either way b = M^-½ r.
    m[kept] = np.eye(3) - np.einsum("nir,njr->nij", uk, uk)
    if a_out.shape[0]:
        g = np.einsum("nia,ar->nir", a_out, sub.v / sub.s)
        m[~kept] = np.eye(3) + np.einsum("nir,njr->nij", g, g)
    ev, vec = np.linalg.eigh(m)
    ev = np.maximum(ev, LEVERAGE_FLOOR)
    proj = np.einsum("nji,nj->ni", vec, wr)  # wr in M's eigenbasis
    b = np.einsum("nij,nj->ni", vec, proj / np.sqrt(ev))
    e = np.where(kept[:, None], np.einsum("nij,nj->ni", vec, proj / ev), wr)
    return e, b


def _worst(kept: npt.NDArray[np.bool_], score: npt.NDArray[np.float64], bound: float) -> int | None:
    """The kept row of largest score beyond ``bound``, or None."""
    idx = np.flatnonzero(kept & (score > bound))
    return int(idx[np.argmax(score[idx])]) if idx.size else None


def point_distances(points: tuple[npt.ArrayLike, npt.ArrayLike]) -> tuple[npt.NDArray[np.float64], ...]:
    """Rigid-body check of the tracker points: both sit on the platform, so |O2' - O1'| is the same
    in every row up to the tracker noise. This sees what the pose cannot: at phi = 0 an error along
    O1'O2' (m2x_mm) leaves Eq. 12's pose unchanged to first order.

    points: (m1, m2), (n, 2) each [mm]. Returns each row's distance minus the campaign's median (n,)
    [mm], the same in units of its robust scale (n,) [-], and the median (a 0-d array) [mm].
    """
    a, b = (np.asarray(v, dtype=np.float64).reshape(-1, 2) for v in points)
    dist = np.hypot(*(b - a).T)
    mid = np.median(dist)
    # along O1'O2' each point has at most the larger axis noise: σ_d <= sqrt(2) max(σx, σy)
    sigma = np.sqrt(2.0) * max(TRACKER_SIGMA_X_MM, TRACKER_SIGMA_Y_MM)
    scale = max(sigma, MAD_TO_SIGMA * float(np.median(np.abs(dist - mid))))
    return dist - mid, np.abs(dist - mid) / scale, mid


def tracker_point_offsets(
    points: tuple[npt.ArrayLike, npt.ArrayLike], residuals: npt.NDArray[np.float64], offset_mm: float
) -> npt.NDArray[np.float64]:
    """How far the measured O1', O2' (points: (n, 2) each [mm]) lie from where the fit of the other
    rows puts them (its pose: measured minus ``residuals`` (n, 3), O2' ``offset_mm`` along X'):
    (n, 2) [mm]."""
    a, b = (np.asarray(v, dtype=np.float64).reshape(-1, 2) for v in points)
    pose = pose_from_points(a, b) - residuals
    o2 = pose[:, :2] + offset_mm * np.column_stack([np.cos(pose[:, 2]), np.sin(pose[:, 2])])
    return np.column_stack([np.hypot(*(a - pose[:, :2]).T), np.hypot(*(b - o2).T)])


class _RowScreen:
    """The state of one outlier test (:func:`screen_rows`): the campaign, the bound and which rows are
    in the core fit (``kept``), with the steps of the test as methods."""

    def __init__(
        self,
        base: Geometry,
        targets: npt.NDArray[np.float64],
        alpha_cmd: npt.NDArray[np.float64],
        measured: npt.NDArray[np.float64],
        max_iter: int,
        points: tuple[npt.ArrayLike, npt.ArrayLike] | None,
        sigma: npt.ArrayLike | None = None,
    ) -> None:
        self.base, self.targets, self.alpha_cmd, self.measured = base, targets, alpha_cmd, measured
        self.max_iter, self.points, self.sigma = max_iter, points, sigma
        self.n = n = measured.shape[0]
        self.bound = outlier_threshold(n)
        self.trim = self.bound / OUTLIER_MARGIN  # the Gaussian bound: rows beyond it stay out of the core fit
        self.w3 = row_weights(1, sigma)
        # design_blocks weighs by the paper tracker's FIT_ROW_WEIGHTS: rescaled to the campaign's (1.0 for it)
        self.block_scale = (self.w3 / FIT_ROW_WEIGHTS)[None, :, None]
        self.floor = screen_floor(sigma)
        self.dist_off = self.dist_score = None
        self.mid: float | None = None
        if points is None:
            self.testable = np.ones(n, dtype=bool)
        else:
            self.dist_off, self.dist_score, mid = point_distances(points)
            self.mid = float(mid)  # the campaign's median distance of the two points [mm]
            # two points not the platform's distance apart: out, whatever the pose
            self.testable = self.dist_score <= self.bound
        self.kept = self.testable.copy()

    def check_distances(self) -> None:
        """Refuse a campaign with too many rows whose two points are not the platform's distance apart."""
        kept, n = self.kept, self.n
        if self.dist_score is None or kept.sum() >= identifiable_parameters(self.targets[kept], self.base):
            return
        worst = np.argsort(-self.dist_score)[:MAX_LISTED_ROWS]
        if self.dist_off is None:
            raise RuntimeError("the distance offsets unset: point_distances sets them with their scores")
        raise CalibrationError(
            f"{n - int(kept.sum())} of {n} rows have their two tracker points not the platform's fixed distance "
            f"apart (the campaign's median {self.mid:.3f} mm), too many to drop: check the tracker data; worst: "
            + ", ".join(f"row {j + 1} ({self.dist_off[j]:+.3f} mm)" for j in worst)
        )

    def judge(self, wr, sub, a_out):
        """Leave-one-out residuals (n, 3) [mm, mm, rad], their scale (3,), pose score (n,), row score (n,)."""
        e, b = _leave_one_out(wr, self.kept, sub, a_out)
        seen = self.w3 > 0  # a DOF the instrument does not read has weight 0 and no residual
        e = np.divide(e, self.w3, out=np.zeros_like(e), where=seen)  # back to mm, mm, rad
        b = np.divide(b, self.w3, out=np.zeros_like(b), where=seen)
        # robust scale over every testable row (rows out of the fit too: the median does not care, and
        # the scale cannot shrink as rows leave the core), never below the tracker's noise
        scale = np.maximum(self.floor, MAD_TO_SIGMA * np.median(np.abs(b[self.testable]), axis=0))
        pose_score = np.max(np.abs(b) / scale, axis=1)
        return e, scale, pose_score, pose_score if self.dist_score is None else np.maximum(pose_score, self.dist_score)

    def result(self, judged, dropped) -> OutlierScreen:
        e, scale, pose_score, _ = judged
        return OutlierScreen(
            e,
            scale,
            pose_score,
            self.bound,
            dropped,
            self.dist_score,
            self.dist_off,
            None if self.points is None or self.mid is None else tracker_point_offsets(self.points, e, self.mid),
        )

    def trim_worst(self, score) -> bool:
        """Leave the worst kept row beyond the Gaussian bound out of the core fit, if enough rows stay."""
        i = _worst(self.kept, score, self.trim)
        if i is None:
            return False
        keep = self.kept.copy()
        keep[i] = False
        if keep.sum() < identifiable_parameters(self.targets[keep], self.base):
            return False  # the core is as small as a fit allows: judge with it
        self.kept[i] = False
        return True

    def enough(self, judged) -> None:
        """Refuse a campaign that would keep fewer rows than a fit needs."""
        keep, n = self.kept, self.n
        left = int(keep.sum())
        if left < identifiable_parameters(self.targets[keep], self.base):
            rows = tuple(sorted(int(j) for j in np.argsort(-judged[3])[: n - left]))
            worst = "; ".join(self.result(judged, rows).describe_rows(self.targets))
            raise CalibrationError(
                f"{n - left} of {n} measured poses disagree with the fit of the rest, too many to drop (fewer than "
                f"the {identifiable_parameters(self.targets[keep], self.base)} poses a fit needs would be left): the data do not fit "
                f"this robot's model (wrong robot description, units or commands?); worst: {worst}"
            )

    def fit_nonlinear(self):
        """Our fit on the kept rows, and every row judged against it."""
        kept, base = self.kept, self.base
        sel = slice(None) if kept.all() else kept
        fit = fit_ours(base, self.alpha_cmd[sel], self.measured[sel], self.max_iter, self.sigma)
        model = fit.identification.geometry
        pred = forward(model, self.alpha_cmd, initial=self.measured)
        a_out = np.empty((0, 3, base.n_params)) if kept.all() else design_blocks(pred[~kept], model) * self.block_scale
        return fit, self.judge((self.measured - pred) * self.w3, fit.subspace, a_out)

    def trim_linear(self) -> None:
        """The core fit's first stage, linear about the nominal model (the first Gauss-Newton step), so
        that a gross outlier cannot steer the nonlinear fit (measured: a 10 mm one drives it to a
        geometry that cannot assemble): the worst row beyond the Gaussian bound leaves, and again."""
        base, kept = self.base, self.kept
        pred0 = forward(base, self.alpha_cmd, initial=self.measured)
        a0 = design_blocks(pred0, base) * self.block_scale
        wr0 = (self.measured - pred0) * self.w3
        while True:
            ak = (a0 if kept.all() else a0[kept]).reshape(-1, base.n_params)
            u, s, vt = lapack_svd(ak, full=ak.shape[0] < ak.shape[1])  # only a screen: economy always
            rank = int(np.sum(s > rank_rtol(self.sigma) * s[0]))
            sub = Subspace(u[:, :rank], s[:rank], vt[:rank].T)
            del u, ak
            step = sub.v @ ((sub.u.T @ wr0[kept].reshape(-1)) / sub.s)
            if not self.trim_worst(self.judge(wr0 - a0 @ step, sub, a0[~kept])[3]):
                break

    def trim_nonlinear(self):
        """The core fit's second stage, nonlinear: the worst row beyond the bound leaves, and again."""
        while True:
            fit, judged = self.fit_nonlinear()
            if not self.trim_worst(judged[3]):
                return fit, judged

    def readmit(self, fit, judged):
        """The verdict: the rows left out come back one at a time, the one most consistent with the fit
        of the rows in first (a forward search), each time fitted again, until the next one lies beyond
        the bound (the Gaussian one with the margin for unmodelled errors): those left are the
        outliers. One at a time, because clean rows left out together (an isolated pose and its
        nearest neighbour) see each other's help only once both are back."""
        while True:
            outside = np.flatnonzero(self.testable & ~self.kept)
            if not outside.size:
                return fit, judged
            j = int(outside[np.argmin(judged[3][outside])])
            if judged[3][j] > self.bound:
                return fit, judged
            self.kept[j] = True
            fit, judged = self.fit_nonlinear()


def screen_rows(
    base: Geometry,
    targets: npt.NDArray[np.float64],
    alpha_cmd: npt.NDArray[np.float64],
    measured: npt.NDArray[np.float64],
    max_iter: int,
    points: tuple[npt.ArrayLike, npt.ArrayLike] | None = None,
    sigma: npt.ArrayLike | None = None,
) -> tuple[OutlierScreen, FitResult]:
    """The outlier test (see :func:`screen_outliers`). Returns the screen and the final fit of method
    "ours" on the rows it keeps (the same computation as ``identify`` on them). sigma: the pose σ
    (3,) the campaign's instrument gives (None: the paper's tracker).

    The core fit: one at a time, the worst row beyond the Gaussian bound leaves the fit, which is
    repeated, so that no wrong row pulls the fit (and with it the others' residuals and their scale)
    while the rows are judged, first linearly, then nonlinearly; then the rows left out are readmitted
    one by one while they agree (on clean paper48 campaigns no row leaves it)."""
    screen = _RowScreen(base, targets, alpha_cmd, measured, max_iter, points, sigma)
    screen.check_distances()
    screen.trim_linear()
    fit, judged = screen.readmit(*screen.trim_nonlinear())
    screen.enough(judged)
    if not fit.converged:
        raise not_converged(fit, max_iter)
    return screen.result(judged, tuple(int(j) for j in np.flatnonzero(~screen.kept))), fit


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
    from fourrrr.calibration.repeat_screen import screen_repeated  # it builds on this module's screen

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
    from fourrrr.calibration.repeat_screen import screen_repeated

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
