"""The outlier test of a campaign: every measured pose against the geometric fit of the others.

``fourrrr.compensation.calibrate`` (through ``identify_screened``, module ``screened``) tests every
measured pose against the others before it trusts them (``screen_outliers``; this module's
:func:`screen_rows` is the test, ``outlier_screen.OutlierScreen`` its result): the pose residual (δx, δy, δφ) of Eq. 12 against the geometric fit
of the *other* rows (a core fit that no suspect row pulls), standardised by a robust residual
scale that is never below the tracker's noise, against a Bonferroni bound over the 3n residuals
with a margin for the unmodelled (transmission) errors a real robot leaves; with the tracker
points known, also the distance of the two points, fixed on the platform. Rows beyond the bound
are refused with an :class:`OutlierError` naming them, or, with ``drop_outliers=True``, left out
of the fit. :func:`fourrrr.calibration.pose_count.minimum_poses` says how many poses a plan needs.
"""

from __future__ import annotations

from statistics import NormalDist

import numpy as np
import numpy.typing as npt

from fourrrr.calibration.identifiability import Subspace, lapack_svd, rank_rtol
from fourrrr.calibration.identification import FitResult, fit_ours, not_converged
from fourrrr.calibration.outlier_screen import MAX_LISTED_ROWS, OutlierScreen
from fourrrr.calibration.pose_count import identifiable_parameters
from fourrrr.errors import CalibrationError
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
# on drawn 'paper' robots (now 'paper-no-backlash': no dead band): paper48 and varied-phi at most 0.98 (500 robots each), Halton 24 and 30
# poses 1.8 and 1.3 (500 each), the I-optimal optimal48 1.18 (1,000; a D-optimal plan chosen for the geometry
# alone reached 2.04, at a pose it sampled alone, e.g. (-30, -60, +2°), whose transmission error no
# other pose shows). 2.5 keeps them all in with 20 % to spare. On the dead-band "paper" robots (issue 27,
# 500 each, analytic): paper48 0.97, varied-phi 0.98, optimal48 1.12, direction-varied 1.09.
# On the embedded robot (residual scale ~60 µm and 0.06°) a 1 mm error of m1x_mm or m2x_mm
# is then caught in every row (by the points' distance), of m1y_mm in 45-47 of 48 rows; an error of
# O2' across the platform (m2y_mm, orientation only) from 1.5 mm (0.86°) on.
OUTLIER_MARGIN = 2.5
LEVERAGE_FLOOR = 1e-12  # eigenvalues of I - H below this: a direction one pose alone determines [-]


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
