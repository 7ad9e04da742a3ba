"""Identification of the 28 geometric errors from measured poses (SPEC §8, Eq. 11).

Two methods:

- ``"paper"``: one linear least-squares solve of ``δX = Je δd`` about the nominal model,
  unweighted Je, rows in raw mm and rad, minimum-norm over the unidentifiable directions.
- ``"ours"``: full nonlinear least squares, Gauss-Newton on the servo-compliant model
  ``forward(g(d), alpha_cmd)`` (its exact Jacobian is Je_W at the model's settled pose),
  rows weighted by the tracker noise (so mm and rad count for what they are worth),
  parameters scaled to a common size, truncated SVD, iterated to convergence. A fit that
  reaches its iteration cap without meeting the step tolerance raises
  :class:`CalibrationError`; it is never reported as a result.

Both report the identifiability of the plan: rank, singular values, condition number, the
unidentifiable parameter combinations and the parameter standard deviations from the noise.
Beyond ``FULL_SVD_MAX_ROWS`` rows every SVD is the economy one of the (3n, 28) stacked matrix:
memory and time linear in the number of poses n.

``calibrate`` tests every measured pose against the others before it trusts them
(:func:`screen_outliers`): the pose residual (δx, δy, δφ) of Eq. 12 against the geometric fit
of the *other* rows (a core fit that no suspect row pulls), standardised by a robust residual
scale that is never below the tracker's noise, against a Bonferroni bound over the 3n residuals
with a margin for the unmodelled (transmission) errors a real robot leaves; with the tracker
points known, also the distance of the two points, fixed on the platform. Rows beyond the bound
are refused with an :class:`OutlierError` naming them, or, with ``drop_outliers=True``, left out
of the fit. :func:`minimum_poses` says how many poses a plan needs.

The residual ``residual(d, ...)`` is a pure function of the parameter vector.
"""

from __future__ import annotations

import copy
import os
from dataclasses import dataclass, field, replace
from statistics import NormalDist

import numpy as np
import numpy.typing as npt

from fourrrr.determinism import single_threaded
from fourrrr.model.error_model import transfer_matrix
from fourrrr.model.geometry import IS_ANGLE, N_CHAINS, N_PARAMS, PARAM_NAMES, PARAM_UNITS, Geometry
from fourrrr.model.kinematics import WorkspaceError, forward
from fourrrr.measure.campaign import (TRACKER_OFFSET_MM, TRACKER_SIGMA_X_MM, TRACKER_SIGMA_Y_MM, LaserTracker,
                                 pose_from_points)
from fourrrr.errors import CalibrationError, InputError, OutlierError

# The fit's row weight (x and y alike): SPEC §6's 1.048 and 1.071 µm rounded to one value. Every
# calibration and trained model of the project was computed with it, so it stays; the outlier test
# judges against the tracker's own constants (POSE_SIGMA).
TRACKER_SIGMA_MM = 1.06e-3  # per-axis tracker noise, mean of SPEC §6's 1.048 and 1.071 µm [mm]
#: Orientation noise of Eq. 12 from two points `TRACKER_OFFSET_MM` apart [rad].
PHI_SIGMA_RAD = np.sqrt(2.0) * TRACKER_SIGMA_MM / TRACKER_OFFSET_MM
ANGLE_SCALE_MM = 100.0  # an angle error of 1 rad counts as this many mm in the minimum-norm solve [mm/rad]
RANK_RTOL_EXACT = 1e-9  # unweighted solve: only exactly dependent directions (s < this × s_max) are dropped
# Weighted solve: at phi = 0 the 8 directions dbeta/dL3 ~ dXO/dYO are seen only through the tiny
# settled phi (s ~ 1e-6 s_max, noise-dominated); the 20 others reach ~1e-3, a full-rank varied-phi
# plan ~7e-4. Cut in the gap.
RANK_RTOL_WEIGHTED = 1e-4
# Gauss-Newton iteration cap: clean 48-pose campaigns of the paper's robots converge in 8-10
# iterations, 20-pose Halton plans (slow along their weakly seen directions) in up to 19.
MAX_ITER = 50
STEP_TOL = 1e-10  # stop when the scaled parameter step is below this [mm]
# Up to this many stacked rows (400 poses, the largest campaign of the learning curve) the SVD is the
# full one, bit for bit as before (its u is at most 1,200² doubles, 11.5 MB); beyond, the economy one.
FULL_SVD_MAX_ROWS = 1200

METHODS = ("paper", "ours")

# --- the outlier test ---------------------------------------------------------------------------
#: Tracker noise of one measured pose (δx [mm], δy [mm], δφ [rad]): SPEC §6's per-axis σ, and the
#: orientation noise of Eq. 12 from the tracker's own formula.
POSE_SIGMA = np.array([TRACKER_SIGMA_X_MM, TRACKER_SIGMA_Y_MM, LaserTracker(seed=0).sigma_phi_rad])
MAD_TO_SIGMA = 1.4826  # 1 / Φ⁻¹(3/4): a Gaussian's median absolute value times this is its σ [-]
OUTLIER_ALPHA = 1e-3  # family-wise false-alarm probability of the test, were the residuals Gaussian [-]
# The residual a geometric fit leaves on a real robot is a smooth systematic field (the reducers'
# transmission error), not Gaussian noise. The margin a clean campaign needs (its largest score
# against the Gaussian Bonferroni bound, through screen_outliers), measured with the analytic backend
# on drawn 'paper' robots: paper48 and varied-phi at most 0.98 (500 robots each), Halton 24 and 30
# poses 1.8 and 1.3 (500 each), the D-optimal optimal48 2.04 (1,000; at a pose it samples alone,
# e.g. (-30, -60, +2°), whose transmission error no other pose shows). 2.5 keeps them all in with 20 %
# to spare. On the embedded robot (residual scale ~60 µm and 0.06°) a 1 mm error of m1x_mm or m2x_mm
# is then caught in every row (by the points' distance), of m1y_mm in 45-47 of 48 rows; an error of
# O2' across the platform (m2y_mm, orientation only) from 1.5 mm (0.86°) on.
OUTLIER_MARGIN = 2.5
LEVERAGE_FLOOR = 1e-12  # eigenvalues of I - H below this: a direction one pose alone determines [-]
MAX_LISTED_ROWS = 10  # an outlier message names at most this many rows



@dataclass(frozen=True)
class Identifiability:
    """Identifiability of a plan: what the measurements can and cannot tell apart.

    singular_values: of the (weighted, scaled) stacked matrix, descending.
    null_space: shape (28 - rank, 28), unit vectors in parameter units (rad, mm) of the
    combinations the plan cannot see. std: shape (28,) standard deviation of each identified
    parameter from the measurement noise [rad, mm], on the identifiable subspace.
    """

    rank: int
    singular_values: npt.NDArray[np.float64]
    condition_number: float
    null_space: npt.NDArray[np.float64]
    std: npt.NDArray[np.float64]

    def null_combinations(self, top: int = 3) -> list[str]:
        """Each unidentifiable direction as its largest components, e.g. ``+0.71·dbeta_1 -0.70·dXO_1``."""
        out = []
        for v in self.null_space:
            order = np.argsort(-np.abs(v))[:top]
            terms = [f"{v[i]:+.2f}·{PARAM_NAMES[i]}" for i in order if abs(v[i]) > 0.05]
            out.append(" ".join(terms))
        return out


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
    """

    residuals: npt.NDArray[np.float64]
    scale: npt.NDArray[np.float64]
    score: npt.NDArray[np.float64]
    threshold: float
    dropped: tuple[int, ...]
    distance_score: npt.NDArray[np.float64] | None = None
    distance_offset: npt.NDArray[np.float64] | None = None
    point_offsets: npt.NDArray[np.float64] | None = None

    @property
    def kept(self) -> npt.NDArray[np.bool_]:
        """(n,) True for the rows the fit uses."""
        keep = np.ones(self.score.shape[0], dtype=bool)
        keep[list(self.dropped)] = False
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
            text = (f"row {i + 1} (x_mm={x:g}, y_mm={y:g}, phi_deg={np.degrees(phi):g}): {np.hypot(ex, ey):.3f} mm "
                    f"from the fit of the others (δx {ex:+.3f} mm, δy {ey:+.3f} mm, δφ {np.degrees(ephi):+.4f}°; "
                    f"{self.score[i]:.1f}× the residual scale)")
            if self.point_offsets is not None and self.distance_offset is not None:
                text += (f", O1' (m1x_mm, m1y_mm) {self.point_offsets[i, 0]:.3f} mm off, O2' (m2x_mm, m2y_mm) "
                         f"{self.point_offsets[i, 1]:.3f} mm off, |O2' - O1'| {self.distance_offset[i]:+.3f} mm "
                         f"from the campaign's median")
            parts.append(text)
        if len(rows) > MAX_LISTED_ROWS:
            parts.append(f"and {len(rows) - MAX_LISTED_ROWS} more")
        return parts

    def scale_text(self) -> str:
        """The residual scale and the bound, in words."""
        return (f"residual scale {self.scale[0] * 1e3:.1f} µm, {self.scale[1] * 1e3:.1f} µm, "
                f"{np.degrees(self.scale[2]):.4f}° (x, y, phi), bound {self.threshold:.2f}× that")

    def error(self, targets: npt.NDArray[np.float64]) -> OutlierError:
        """The refusal of the dropped rows: one line naming each (see :meth:`describe_rows`), and what to do."""
        k = len(self.dropped)
        return OutlierError(
            f"{k} measured pose{'s' if k > 1 else ''} of {self.score.shape[0]} disagree{'' if k > 1 else 's'} with the "
            f"geometric fit of the others beyond the tracker noise and the unmodelled errors ({self.scale_text()}): "
            f"{'; '.join(self.describe_rows(targets))}; check {'these rows' if k > 1 else 'that row'}, or drop "
            f"{'them' if k > 1 else 'it'} explicitly (--drop-outliers)", self)


@dataclass(frozen=True)
class Identification:
    """Result of an identification.

    errors: the identified 28-vector [rad, mm]; geometry: the calibrated model.
    residual_rms: RMS of the pose residuals after the fit, per DOF (3,) [mm, mm, rad].
    screen: the outlier test that ``calibrate`` ran (None from ``identify``); the fit used only
    ``screen.kept`` rows.
    """

    method: str
    errors: npt.NDArray[np.float64]
    geometry: Geometry
    identifiability: Identifiability
    iterations: int
    residual_rms: npt.NDArray[np.float64]
    history: list[float] = field(default_factory=list)
    screen: OutlierScreen | None = None

    def report(self, targets: npt.NDArray[np.float64] | None = None) -> str:
        """Human-readable identification report (Table IV style plus identifiability).

        targets: (n, 3) the rows given to ``calibrate`` [mm, mm, rad], to name dropped rows by pose.
        """
        idf = self.identifiability
        lines = [
            f"method: {self.method}   iterations: {self.iterations}",
            f"rank {idf.rank} of {N_PARAMS}   condition number {idf.condition_number:.3g}",
            "singular values: " + " ".join(f"{s:.3g}" for s in idf.singular_values),
            f"residual RMS: dx {self.residual_rms[0] * 1e3:.2f} µm, dy {self.residual_rms[1] * 1e3:.2f} µm, "
            f"dphi {np.degrees(self.residual_rms[2]):.5f}°",
            "",
            f"{'parameter':<10}{'identified':>14}{'std':>12}  unit",
        ]
        for i, name in enumerate(PARAM_NAMES):
            scale, unit = (1e3, "mrad") if PARAM_UNITS[i] == "rad" else (1e3, "µm")
            std = idf.std[i] * scale
            std_s = f"{std:12.4f}" if np.isfinite(std) else f"{'-':>12}"
            lines.append(f"{name:<10}{self.errors[i] * scale:14.4f}{std_s}  {unit}")
        if idf.null_space.shape[0]:
            lines.append("")
            lines.append(f"unidentifiable combinations ({idf.null_space.shape[0]}), minimum-norm solution taken:")
            lines.extend(f"  {c}" for c in idf.null_combinations())
        sc = self.screen
        if sc is not None and sc.dropped:
            lines.append("")
            lines.append(f"outliers dropped ({len(sc.dropped)} of {sc.score.shape[0]} rows, fit on the other "
                         f"{sc.score.shape[0] - len(sc.dropped)}; {sc.scale_text()}):")
            if targets is None:
                lines.append("  rows " + ", ".join(str(i + 1) for i in sc.dropped))
            else:
                lines.extend(f"  {part}" for part in sc.describe_rows(targets))
        return "\n".join(lines)


def parameter_scale() -> npt.NDArray[np.float64]:
    """Column scaling that brings rad and mm to one size: angles × ``ANGLE_SCALE_MM``. Shape (28,)."""
    return np.where(IS_ANGLE, ANGLE_SCALE_MM, 1.0)


def row_weights(n_poses: int) -> npt.NDArray[np.float64]:
    """Noise weights 1/σ for stacked rows (δx, δy, δφ per pose), shape (3 n,)."""
    w = np.array([1.0 / TRACKER_SIGMA_MM, 1.0 / TRACKER_SIGMA_MM, 1.0 / PHI_SIGMA_RAD])
    return np.tile(w, n_poses)


def stacked_jacobian(model: Geometry, poses: npt.NDArray[np.float64], weighted: bool) -> npt.NDArray[np.float64]:
    """Je (or Je_W) of every pose stacked: shape (3 n, 28)."""
    return transfer_matrix(model, poses, weighted=weighted).reshape(-1, N_PARAMS)


def residual(d: npt.NDArray[np.float64], base: Geometry, alpha_cmd: npt.NDArray[np.float64],
             measured: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Measured minus model-predicted poses for errors ``d``, stacked shape (3 n,) [mm, mm, rad].

    d: (28,) [rad, mm]; base: supplies the nominal dimensions; alpha_cmd: (n, 4) [rad]
    commanded at each pose; measured: (n, 3) [mm, mm, rad].
    """
    predicted = forward(base.with_errors(d), alpha_cmd, initial=measured)
    return (measured - predicted).reshape(-1)


@dataclass(frozen=True)
class _Subspace:
    """The identifiable part of a truncated SVD ``a ≈ u s vᵀ``: u (3n, r), s (r,), v (28, r)."""

    u: npt.NDArray[np.float64]
    s: npt.NDArray[np.float64]
    v: npt.NDArray[np.float64]


def _svd(a: npt.NDArray[np.float64]) -> tuple[npt.NDArray[np.float64], ...]:
    """SVD of a stacked matrix (m, 28): u (m, k), s (k,), vt (28, 28), k = min(m, 28) beyond
    ``FULL_SVD_MAX_ROWS`` rows, where memory and time grow linearly with m."""
    # The economy u is (m, 28), not (m, m): the full u of 5,040 poses alone is 15,120² doubles (1.8 GB),
    # of 10^6 poses 72 TB. Up to FULL_SVD_MAX_ROWS rows the full SVD is kept: its first 28 columns of u
    # differ from the economy ones in the last bit (LAPACK builds Q in another order), and every
    # calibration the project has published was computed with it. With fewer rows than parameters it
    # is needed anyway, so that vt spans all 28 parameters (the null space is complete).
    return _lapack_svd(a, full=a.shape[0] <= FULL_SVD_MAX_ROWS or a.shape[0] < a.shape[1])


def _lapack_svd(a: npt.NDArray[np.float64], full: bool) -> tuple[npt.NDArray[np.float64], ...]:
    """``np.linalg.svd``; where its divide-and-conquer driver (gesdd) fails to converge on a finite
    matrix (rare; met once: the Gauss-Newton fit of a 48-pose campaign holding a 1 mm outlier), the
    slower QR-iteration driver (gesvd), which does not fail that way."""
    try:
        return np.linalg.svd(a, full_matrices=full)
    except np.linalg.LinAlgError:
        if not np.all(np.isfinite(a)):
            raise
        import scipy.linalg

        return scipy.linalg.svd(a, full_matrices=full, lapack_driver="gesvd")


def _identifiability(a: npt.NDArray[np.float64], col_scale: npt.NDArray[np.float64],
                     rtol: float) -> tuple[Identifiability, npt.NDArray[np.float64], _Subspace]:
    """SVD of the (weighted, column-scaled) matrix ``a`` (3n, 28). Returns the report, its
    pseudo-inverse (28, 3n) and the identifiable subspace."""
    u, s, vt = _svd(a)
    keep = s > rtol * s[0]
    rank = int(keep.sum())
    s_r, v_r, u_r = s[:rank], vt[:rank].T, u[:, :rank]
    pinv = (v_r / s_r) @ u_r.T  # in scaled parameters
    null = vt[rank:] / col_scale[None, :]  # back to rad / mm
    null /= np.linalg.norm(null, axis=1, keepdims=True)
    cov_scaled = (v_r / s_r ** 2) @ v_r.T
    std = np.sqrt(np.diag(cov_scaled)) / col_scale
    idf = Identifiability(rank=rank, singular_values=s, condition_number=float(s_r[0] / s_r[-1]),
                          null_space=null, std=std)
    return idf, pinv, _Subspace(u_r, s_r, v_r)


@dataclass(frozen=True)
class _Fit:
    """One Gauss-Newton run of method "ours". subspace: of its last linearisation."""

    identification: Identification
    subspace: _Subspace
    converged: bool
    last_step_mm: float  # largest scaled parameter step of the last iteration [mm]


def _fit_ours(base: Geometry, alpha_cmd: npt.NDArray[np.float64], measured: npt.NDArray[np.float64],
              max_iter: int) -> _Fit:
    """Gauss-Newton of method "ours" (see module doc); reports, does not raise, non-convergence."""
    n = measured.shape[0]
    w = row_weights(n)
    scale = parameter_scale()
    d = np.zeros(N_PARAMS)
    history: list[float] = []
    idf = sub = None
    it = 0
    step_max = np.inf
    for it in range(1, max_iter + 1):
        try:
            model = base.with_errors(d)
            predicted = forward(model, alpha_cmd, initial=measured)
        except (WorkspaceError, ValueError) as exc:
            if it == 1:
                raise  # the data themselves (commands the nominal model cannot reach)
            raise CalibrationError(
                f"method 'ours': Gauss-Newton diverged at iteration {it} (noise-weighted residual RMS "
                f"{history[-1]:.4g} σ the iteration before): {exc}; the measurements do not fit the model: look "
                f"for outlying rows or a wrong robot description") from None
        r = (measured - predicted).reshape(-1)
        history.append(float(np.sqrt(np.mean((w * r) ** 2))))
        a = stacked_jacobian(model, predicted, weighted=True) * w[:, None] / scale[None, :]
        idf, pinv, sub = _identifiability(a, scale, RANK_RTOL_WEIGHTED)
        step = (pinv @ (w * r)) / scale
        d = d + step
        step_max = float(np.max(np.abs(step * scale)))
        if step_max < STEP_TOL:
            break
    assert idf is not None and sub is not None
    r = residual(d, base, alpha_cmd, measured).reshape(n, 3)
    ident = Identification("ours", d, base.with_errors(d), idf, it, np.sqrt(np.mean(r ** 2, axis=0)), history)
    return _Fit(ident, sub, step_max < STEP_TOL, step_max)


def _not_converged(fit: _Fit, max_iter: int) -> CalibrationError:
    h = fit.identification.history
    return CalibrationError(
        f"method 'ours': Gauss-Newton did not converge in {max_iter} iterations: last parameter step "
        f"{fit.last_step_mm:.3g} mm (scaled; tolerance {STEP_TOL:g} mm), noise-weighted residual RMS "
        f"{h[-1]:.4g} σ (first {h[0]:.4g} σ); the measurements do not fit the model: look for outlying rows "
        f"or a wrong robot description")


def _as_arrays(*arrays: npt.ArrayLike) -> list[npt.NDArray[np.float64]]:
    return [np.asarray(a, dtype=np.float64) for a in arrays]


@single_threaded
def identify(
    targets: npt.NDArray[np.float64],
    alpha_cmd: npt.NDArray[np.float64],
    measured: npt.NDArray[np.float64],
    method: str = "ours",
    nominal: Geometry | None = None,
    max_iter: int = MAX_ITER,
) -> Identification:
    """Identify the 28 errors from measured poses.

    targets: (n, 3) the poses the commands were computed for by the nominal model
    [mm, mm, rad]; alpha_cmd: (n, 4) the commands sent [rad]; measured: (n, 3) the tracker's
    poses [mm, mm, rad]. method: ``"paper"`` or ``"ours"`` (see module doc). max_iter: the
    Gauss-Newton cap of ``"ours"``; reaching it without meeting ``STEP_TOL`` raises
    :class:`CalibrationError`. No outlier test here: that is :func:`calibrate`'s.
    """
    if method not in METHODS:
        raise InputError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    base = nominal if nominal is not None else Geometry.nominal()
    targets, alpha_cmd, measured = _as_arrays(targets, alpha_cmd, measured)
    n = targets.shape[0]
    if method == "paper":
        # Eq. 11 as printed: one unweighted solve about the nominal model at the targets.
        a = stacked_jacobian(base, targets, weighted=False)
        idf, pinv, _ = _identifiability(a, np.ones(N_PARAMS), RANK_RTOL_EXACT)
        dx = (measured - forward(base, alpha_cmd, initial=targets)).reshape(-1)
        d = pinv @ dx
        idf = replace(idf, std=_paper_std(pinv, n))
        r = residual(d, base, alpha_cmd, measured).reshape(n, 3)
        return Identification(method, d, base.with_errors(d), idf, 1, np.sqrt(np.mean(r ** 2, axis=0)))
    fit = _fit_ours(base, alpha_cmd, measured, max_iter)
    if not fit.converged:
        raise _not_converged(fit, max_iter)
    return fit.identification


def _paper_std(pinv: npt.NDArray[np.float64], n: int) -> npt.NDArray[np.float64]:
    """Noise propagated through the paper's unweighted pseudo-inverse: sqrt(diag(P Σ Pᵀ)) [rad, mm]."""
    sigma = 1.0 / row_weights(n)
    cov = (pinv * sigma[None, :] ** 2) @ pinv.T
    return np.sqrt(np.diag(cov))


def predicted_errors(model: Geometry, alpha_cmd: npt.NDArray[np.float64],
                     targets: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Pose errors the model predicts for commands sent for targets: (n, 3) [mm, mm, rad]."""
    return forward(model, alpha_cmd, initial=targets) - targets


# --- how many poses ------------------------------------------------------------------------------

#: Calibration methods of :func:`calibrate`: which identification, and whether IDW of the residuals follows.
COMPENSATION_METHODS = {"paper": ("paper", True), "geometric": ("ours", False), "geometric+idw": ("ours", True)}
PHI_VARIED_RAD = 1e-9  # a plan whose orientations span more than this varies phi [rad]


def identifiable_parameters(targets: npt.ArrayLike) -> int:
    """Parameters a plan of targets (n, 3) [mm, mm, rad] can identify: 28 with phi varied; 20 at a
    single orientation, where each chain's dbeta, dL3 merge with its dXO, dYO (SPEC §8)."""
    phi = np.asarray(targets, dtype=np.float64).reshape(-1, 3)[:, 2]
    return N_PARAMS if np.ptp(phi) > PHI_VARIED_RAD else N_PARAMS - 2 * N_CHAINS


def minimum_poses(targets: npt.ArrayLike, method: str = "geometric") -> int:
    """Fewest poses a calibration of ``method`` needs on this plan: as many as its identifiable
    parameters p (20 at one orientation, 28 with phi varied).

    Each pose gives 3 equations (δx, δy, δφ). With n >= p poses the fit spends on average at most one
    of them per pose, and the outlier test keeps the other 2 n >= 2 p to judge each pose by the rest;
    with fewer, a pose's own residual is mostly fitted away (its leverage nears 1) and a wrong row
    could not be seen. Every method identifies the same p parameters (the paper's unweighted Je has
    the same rank as ours, IDW adds none); ``method`` is one of :data:`COMPENSATION_METHODS` or
    :data:`METHODS`.
    """
    if method not in COMPENSATION_METHODS and method not in METHODS:
        raise InputError(f"method must be one of {', '.join([*COMPENSATION_METHODS, *METHODS])}, got {method!r}")
    return identifiable_parameters(targets)


def check_pose_count(targets: npt.ArrayLike, method: str = "geometric") -> None:
    """Raise :class:`CalibrationError` when targets (n, 3) are fewer than :func:`minimum_poses`."""
    t = np.asarray(targets, dtype=np.float64).reshape(-1, 3)
    n, p, need = t.shape[0], identifiable_parameters(t), minimum_poses(t, method)
    if n < need:
        why = ("phi varied" if p == N_PARAMS else "one orientation, where dbeta and dL3 merge with dXO and dYO")
        raise CalibrationError(
            f"{n} pose{'s' if n != 1 else ''}, fewer than the {p} identifiable parameters of this plan ({why}): "
            f"the {method} calibration needs at least {need} poses (3 equations each: on average one for the fit, "
            f"two to test each pose against the others); measure at least {need} poses")


# --- outliers ------------------------------------------------------------------------------------

def outlier_threshold(n_poses: int) -> float:
    """Bound on a pose's largest standardised residual [-]: the Gaussian Bonferroni bound over the
    3 n residuals at family-wise ``OUTLIER_ALPHA`` (two-sided), times ``OUTLIER_MARGIN``.
    n = 48: 11.24; 10,000: 13.81; 1,000,000: 15.71."""
    # the lower tail, accurate for the tiny probabilities of large n (stdlib: scipy.stats costs 1.5 s to import)
    return OUTLIER_MARGIN * -NormalDist().inv_cdf(OUTLIER_ALPHA / (2 * 3 * n_poses))


def _leave_one_out(wr: npt.NDArray[np.float64], kept: npt.NDArray[np.bool_], sub: _Subspace,
                   a_out: npt.NDArray[np.float64]) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Each row against the fit of the others, in noise-weighted units.

    wr: (n, 3) weighted residuals of every row against the fit of the ``kept`` rows; sub: that
    fit's identifiable subspace (u: the kept rows in order); a_out: (n - k, 3, 28) weighted, scaled
    Jacobian of the rows left out. Returns e (n, 3), the measured pose minus what the fit of the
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


def _weighted_blocks(model: Geometry, poses: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Noise-weighted, scaled Je_W at poses (n, 3): shape (n, 3, 28), the rows of the fit's matrix."""
    return (transfer_matrix(model, poses, weighted=True) * row_weights(1)[None, :, None]
            / parameter_scale()[None, None, :])


def _worst(kept: npt.NDArray[np.bool_], score: npt.NDArray[np.float64], bound: float) -> int | None:
    """The kept row of largest score beyond ``bound``, or None."""
    idx = np.flatnonzero(kept & (score > bound))
    return int(idx[np.argmax(score[idx])]) if idx.size else None


def _distances(points: tuple[npt.ArrayLike, npt.ArrayLike]) -> tuple[npt.NDArray[np.float64], ...]:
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


def _point_offsets(points: tuple[npt.ArrayLike, npt.ArrayLike], residuals: npt.NDArray[np.float64],
                   offset_mm: float) -> npt.NDArray[np.float64]:
    """How far the measured O1', O2' (points: (n, 2) each [mm]) lie from where the fit of the other
    rows puts them (its pose: measured minus ``residuals`` (n, 3), O2' ``offset_mm`` along X'):
    (n, 2) [mm]."""
    a, b = (np.asarray(v, dtype=np.float64).reshape(-1, 2) for v in points)
    pose = pose_from_points(a, b) - residuals
    o2 = pose[:, :2] + offset_mm * np.column_stack([np.cos(pose[:, 2]), np.sin(pose[:, 2])])
    return np.column_stack([np.hypot(*(a - pose[:, :2]).T), np.hypot(*(b - o2).T)])


def _screen(base: Geometry, targets: npt.NDArray[np.float64], alpha_cmd: npt.NDArray[np.float64],
            measured: npt.NDArray[np.float64], max_iter: int,
            points: tuple[npt.ArrayLike, npt.ArrayLike] | None = None) -> tuple[OutlierScreen, _Fit]:
    """The outlier test (see :func:`screen_outliers`). Returns the screen and the final fit of method
    "ours" on the rows it keeps (the same computation as ``identify`` on them)."""
    n = measured.shape[0]
    bound = outlier_threshold(n)
    trim = bound / OUTLIER_MARGIN  # the Gaussian bound: rows beyond it stay out of the core fit
    w3 = row_weights(1)
    dist_off = dist_score = None
    if points is None:
        testable = np.ones(n, dtype=bool)
    else:
        dist_off, dist_score, mid = _distances(points)
        testable = dist_score <= bound  # two points not the platform's distance apart: out, whatever the pose
    kept = testable.copy()
    if dist_score is not None and kept.sum() < identifiable_parameters(targets[kept]):
        worst = np.argsort(-dist_score)[:MAX_LISTED_ROWS]
        raise CalibrationError(
            f"{n - int(kept.sum())} of {n} rows have their two tracker points not the platform's fixed distance "
            f"apart (the campaign's median {float(mid):.3f} mm), too many to drop: check the tracker data; worst: "
            + ", ".join(f"row {j + 1} ({dist_off[j]:+.3f} mm)" for j in worst))

    def judge(wr, sub, a_out):
        """Leave-one-out residuals (n, 3) [mm, mm, rad], their scale (3,), pose score (n,), row score (n,)."""
        e, b = _leave_one_out(wr, kept, sub, a_out)
        e, b = e / w3, b / w3  # back to mm, mm, rad
        # robust scale over every testable row (rows out of the fit too: the median does not care, and
        # the scale cannot shrink as rows leave the core), never below the tracker's noise
        scale = np.maximum(POSE_SIGMA, MAD_TO_SIGMA * np.median(np.abs(b[testable]), axis=0))
        pose_score = np.max(np.abs(b) / scale, axis=1)
        return e, scale, pose_score, pose_score if dist_score is None else np.maximum(pose_score, dist_score)

    def result(judged, dropped):
        e, scale, pose_score, _ = judged
        return OutlierScreen(e, scale, pose_score, bound, dropped, dist_score, dist_off,
                             None if points is None else _point_offsets(points, e, float(mid)))

    def trim_worst(score) -> bool:
        """Leave the worst kept row beyond the Gaussian bound out of the core fit, if enough rows stay."""
        i = _worst(kept, score, trim)
        if i is None:
            return False
        keep = kept.copy()
        keep[i] = False
        if keep.sum() < identifiable_parameters(targets[keep]):
            return False  # the core is as small as a fit allows: judge with it
        kept[i] = False
        return True

    def enough(judged, keep):
        left = int(keep.sum())
        if left < identifiable_parameters(targets[keep]):
            rows = tuple(sorted(int(j) for j in np.argsort(-judged[3])[:n - left]))
            worst = "; ".join(result(judged, rows).describe_rows(targets))
            raise CalibrationError(
                f"{n - left} of {n} measured poses disagree with the fit of the rest, too many to drop (fewer than "
                f"the {identifiable_parameters(targets[keep])} poses a fit needs would be left): the data do not fit "
                f"this robot's model (wrong robot description, units or commands?); worst: {worst}")

    def fit_nonlinear():
        sel = slice(None) if kept.all() else kept
        fit = _fit_ours(base, alpha_cmd[sel], measured[sel], max_iter)
        model = fit.identification.geometry
        pred = forward(model, alpha_cmd, initial=measured)
        a_out = np.empty((0, 3, N_PARAMS)) if kept.all() else _weighted_blocks(model, pred[~kept])
        return fit, judge((measured - pred) * w3, fit.subspace, a_out)

    # The core fit: one at a time, the worst row beyond the Gaussian bound leaves the fit, which is
    # repeated, so that no wrong row pulls the fit (and with it the others' residuals and their scale)
    # while the rows are judged. First linear about the nominal model (the first Gauss-Newton step),
    # so that a gross outlier cannot steer the nonlinear fit (measured: a 10 mm one drives it to a
    # geometry that cannot assemble); then nonlinear. (On clean paper48 campaigns no row leaves it.)
    pred0 = forward(base, alpha_cmd, initial=measured)
    a0 = _weighted_blocks(base, pred0)
    wr0 = (measured - pred0) * w3
    while True:
        ak = (a0 if kept.all() else a0[kept]).reshape(-1, N_PARAMS)
        u, s, vt = _lapack_svd(ak, full=ak.shape[0] < ak.shape[1])  # only a screen: economy always
        rank = int(np.sum(s > RANK_RTOL_WEIGHTED * s[0]))
        sub = _Subspace(u[:, :rank], s[:rank], vt[:rank].T)
        del u, ak
        step = sub.v @ ((sub.u.T @ wr0[kept].reshape(-1)) / sub.s)
        if not trim_worst(judge(wr0 - a0 @ step, sub, a0[~kept])[3]):
            break
    del a0, sub
    while True:
        fit, judged = fit_nonlinear()
        if not trim_worst(judged[3]):
            break

    # The verdict: the rows left out come back one at a time, the one most consistent with the fit of
    # the rows in first (a forward search), each time fitted again, until the next one lies beyond the
    # bound (the Gaussian one with the margin for unmodelled errors): those left are the outliers. One
    # at a time, because clean rows left out together (an isolated pose and its nearest neighbour)
    # see each other's help only once both are back.
    while True:
        outside = np.flatnonzero(testable & ~kept)
        if not outside.size:
            break
        j = int(outside[np.argmin(judged[3][outside])])
        if judged[3][j] > bound:
            break
        kept[j] = True
        fit, judged = fit_nonlinear()
    enough(judged, kept)
    if not fit.converged:
        raise _not_converged(fit, max_iter)
    return result(judged, tuple(int(j) for j in np.flatnonzero(~kept))), fit


@single_threaded
def screen_outliers(targets: npt.ArrayLike, alpha_cmd: npt.ArrayLike, measured: npt.ArrayLike,
                    nominal: Geometry | None = None, max_iter: int = MAX_ITER,
                    points: tuple[npt.ArrayLike, npt.ArrayLike] | None = None) -> OutlierScreen:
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
    comes back for the final fit. targets, alpha_cmd, measured as :func:`identify`. points: the
    measured tracker points (m1, m2), (n, 2) each [mm], if known: then a row whose two points are not
    the platform's fixed distance apart (robust scale, never below the tracker noise, same bound) is
    an outlier too, whatever its pose (at phi = 0 a wrong m2x_mm leaves the pose unchanged), and the
    messages say how far each point is off. Raises :class:`CalibrationError` when the final fit does
    not converge, or when so many rows disagree that fewer poses than a fit needs would be left.
    """
    base = nominal if nominal is not None else Geometry.nominal()
    t, a, m = _as_arrays(targets, alpha_cmd, measured)
    check_pose_count(t, "ours")
    return _screen(base, t, a, m, max_iter, points)[0]


@single_threaded
def calibrate(targets: npt.NDArray[np.float64], alpha_cmd: npt.NDArray[np.float64], measured: npt.NDArray[np.float64],
              method: str = "geometric+idw", nominal: Geometry | None = None, *, drop_outliers: bool = False,
              points: tuple[npt.ArrayLike, npt.ArrayLike] | None = None):
    """Identify and build the compensator of a method: ``paper`` (the paper's linear
    identification + IDW), ``geometric`` (ours) or ``geometric+idw`` (ours + IDW).

    Every row is first tested against the others (:func:`screen_outliers`). Outliers raise
    :class:`OutlierError` naming them; with ``drop_outliers`` they are left out, the fit (and the
    IDW) uses the other rows, and ``identification.screen.dropped`` names them. points: the measured
    tracker points (m1, m2), (n, 2) each [mm], if known (see :func:`screen_outliers`). Raises
    :class:`CalibrationError` for fewer poses than :func:`minimum_poses` or a fit that does not converge.

    Returns (compensator, identification).
    """
    from fourrrr.compensation import GeometricCompensator, IDWCompensator

    try:
        ident_method, with_idw = COMPENSATION_METHODS[method]
    except KeyError:
        raise InputError(f"method must be one of {', '.join(COMPENSATION_METHODS)}, got {method!r}") from None
    targets, alpha_cmd, measured = _as_arrays(targets, alpha_cmd, measured)
    check_pose_count(targets, method)
    base = nominal if nominal is not None else Geometry.nominal()
    screen, fit = _screen(base, targets, alpha_cmd, measured, MAX_ITER, points)
    if screen.dropped:
        if not drop_outliers:
            raise screen.error(targets)
        keep = screen.kept
        targets, alpha_cmd, measured = targets[keep], alpha_cmd[keep], measured[keep]
    # the screen's last fit is method "ours" on exactly these rows: the same numbers as identify's
    ident = fit.identification if ident_method == "ours" else identify(targets, alpha_cmd, measured, ident_method,
                                                                      nominal)
    ident = replace(ident, screen=screen)
    comp = GeometricCompensator(ident.geometry)
    if not with_idw:
        return comp, ident
    # The residual is keyed by the pose the calibrated model expects for the commands sent:
    # commanding the model's IK for x then lands at x + residual(x).
    predicted = forward(ident.geometry, alpha_cmd, initial=measured)
    return IDWCompensator(comp, predicted, measured - predicted), ident


def observability_o1(a: npt.NDArray[np.float64], n_poses: int) -> float:
    """Borm & Menq's observability index O1 = (s_1 ... s_r)^(1/r) / sqrt(m) of a stacked,
    weighted and scaled identification matrix ``a`` (3 m, 28), over its nonzero singular values."""
    s = np.linalg.svd(a, compute_uv=False)
    s = s[s > RANK_RTOL_WEIGHTED * s[0]]
    return float(np.exp(np.mean(np.log(s))) / np.sqrt(n_poses))


def design_blocks(candidates: npt.NDArray[np.float64], model: Geometry | None = None) -> npt.NDArray[np.float64]:
    """Noise-weighted, scaled Je_W of each candidate pose, shape (k, 3, 28)."""
    model = model if model is not None else Geometry.nominal()
    w = row_weights(1)
    return transfer_matrix(model, candidates, weighted=True) * w[None, :, None] / parameter_scale()[None, None, :]


def select_poses(candidates: npt.ArrayLike, budget: int, model: Geometry | None = None) -> npt.NDArray[np.float64]:
    """Greedy D-optimal plan: ``budget`` poses of ``candidates`` (k, 3) [mm, mm, rad] that
    maximise log det of the information matrix AᵀA (the product of the squared singular
    values, i.e. the observability index O1 to the power 2r). Each step adds the candidate
    of largest gain ``log det(I + A_i M⁻¹ A_iᵀ)`` (matrix determinant lemma); a pose may be
    chosen once. Deterministic. Returns (budget, 3).
    """
    cand = np.asarray(candidates, dtype=np.float64).reshape(-1, 3)
    if not 1 <= budget <= cand.shape[0]:
        raise InputError(f"budget must be in 1..{cand.shape[0]} (number of candidates), got {budget}")
    blocks = design_blocks(cand, model)
    # A tiny ridge keeps M invertible while fewer than 28 directions are covered.
    info = 1e-9 * np.mean(np.einsum("kij,kij->k", blocks, blocks)) * np.eye(N_PARAMS)
    free = np.ones(cand.shape[0], dtype=bool)
    chosen: list[int] = []
    for _ in range(budget):
        minv = np.linalg.inv(info)
        inner = np.einsum("kia,ab,kjb->kij", blocks, minv, blocks) + np.eye(3)[None]
        gain = np.linalg.slogdet(inner)[1]
        gain[~free] = -np.inf
        i = int(np.argmax(gain))
        chosen.append(i)
        free[i] = False
        info = info + blocks[i].T @ blocks[i]
    return cand[chosen]
