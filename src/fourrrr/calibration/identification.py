"""Identification of the 7n geometric errors of an n-chain robot from measured poses (SPEC §8, Eq. 11).

Two methods:

- ``"paper"``: one linear least-squares solve of ``δX = Je δd`` about the nominal model,
  unweighted Je, rows in raw mm and rad, minimum-norm over the unidentifiable directions.
- ``"ours"``: full nonlinear least squares, Gauss-Newton on the servo-compliant model
  ``forward(g(d), alpha_cmd)`` (its exact Jacobian is Je_W at the model's settled pose),
  rows weighted by the tracker noise (so mm and rad count for what they are worth),
  parameters scaled to a common size, truncated SVD, iterated to convergence. A fit that
  reaches its iteration cap without meeting the step tolerance raises
  :class:`CalibrationError`; it is never reported as a result.

Both report the identifiability of the plan (:mod:`fourrrr.calibration.identifiability`): rank,
singular values, condition number, the unidentifiable parameter combinations and the parameter
standard deviations from the noise.

The robot is that of the ``nominal`` geometry (default: the paper's 4RRR, 28 parameters).
How many parameters a plan can identify (7n with phi varied, 5n at one orientation, where each
chain's dbeta, dL3 merge with its dXO, dYO) and how many poses it needs: :mod:`fourrrr.calibration.pose_count`.
The outlier test that a calibration runs first is in :mod:`fourrrr.calibration.screened`.

The residual ``residual(d, ...)`` is a pure function of the parameter vector.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from fourrrr.calibration.identifiability import (
    Identifiability,
    Subspace,
    identifiability_of,
    rank_rtol,
)
from fourrrr.determinism import single_threaded
from fourrrr.errors import CalibrationError, InputError
from fourrrr.measure import parameter_scale, row_weights
from fourrrr.measure.design import FIT_POSE_SIGMA
from fourrrr.model import WorkspaceError, forward
from fourrrr.model.description import RobotDescription, expect_robot
from fourrrr.model.error_model import transfer_matrix
from fourrrr.model.geometry import Geometry
from fourrrr.model.kinematics import alpha_columns

if TYPE_CHECKING:
    from fourrrr.calibration.outlier_screen import OutlierScreen

# Gauss-Newton iteration cap: clean 48-pose campaigns of the paper's robots converge in 8-10
# iterations, 20-pose Halton plans (slow along their weakly seen directions) in up to 19.
MAX_ITER = 50
STEP_TOL = 1e-10  # stop when the scaled parameter step is below this [mm]
# A Gauss-Newton step that raises the noise-weighted residual by more than STEP_RISE_RTOL of itself is
# halved, up to STEP_HALVINGS times, and from then on every step must descend (a step that cannot is
# the minimum, to working precision). On a large-residual fit (a 6RRR's geometry under six chains'
# reducer errors, 62-71 σ left) the full steps zig-zag about the minimum (81 -> 243 -> 81 σ, then up
# and down by 4e-5 of itself for 50 steps). Near a minimum a full step may raise the residual by
# rounding (1e-12 of itself): that step is taken as before, so where no step rises by more (the
# paper's robots) the iterates are the full steps, bit for bit.
STEP_HALVINGS = 8
STEP_RISE_RTOL = 1e-9
PAPER = "paper"  # the paper's identification (one linear solve) and, with IDW, its compensation method
OURS = "ours"  # our identification (noise-weighted, servo-compliant, iterated)
IDENTIFICATION_METHODS = (PAPER, OURS)
GEOMETRIC_METHOD = "geometric"  # compensation: inverse kinematics of our identified geometry
GEOMETRIC_IDW_METHOD = "geometric+idw"  # compensation: ours + IDW of the residuals


@dataclass(frozen=True)
class Identification:
    """Result of an identification.

    errors: the identified 7n-vector [rad, mm]; geometry: the calibrated model (of the nominal's robot).
    residual_rms: RMS of the pose residuals after the fit, per DOF (3,) [mm, mm, rad].
    screen: the outlier test that ``identify_screened`` ran (None from ``identify``); the fit used
    only ``screen.kept`` rows.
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

        targets: (m, 3) the rows given to ``calibrate`` [mm, mm, rad], to name dropped rows by pose.
        """
        idf = self.identifiability
        lines = [
            f"method: {self.method}   iterations: {self.iterations}",
            f"rank {idf.rank} of {idf.n_params}   condition number {idf.condition_number:.3g}",
            "singular values: " + " ".join(f"{s:.3g}" for s in idf.singular_values),
            f"residual RMS: dx {self.residual_rms[0] * 1e3:.2f} µm, dy {self.residual_rms[1] * 1e3:.2f} µm, "
            "dphi not measured (the instrument reads no orientation)"
            if np.isnan(self.residual_rms[2])
            else f"dphi {np.degrees(self.residual_rms[2]):.5f}°",
            "",
            f"{'parameter':<10}{'identified':>14}{'std':>12}  unit",
        ]
        units = self.geometry.param_units
        for i, name in enumerate(idf.names):
            scale, unit = (1e3, "mrad") if units[i] == "rad" else (1e3, "µm")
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
            lines.append(
                f"outliers dropped ({len(sc.dropped)} of {sc.score.shape[0]} rows, fit on the other "
                f"{sc.score.shape[0] - len(sc.dropped)}; {sc.scale_text()}):"
            )
            if targets is None:
                lines.append("  rows " + ", ".join(str(i + 1) for i in sc.dropped))
            else:
                lines.extend(f"  {part}" for part in sc.describe_rows(targets))
        return "\n".join(lines)


def stacked_jacobian(model: Geometry, poses: npt.NDArray[np.float64], weighted: bool) -> npt.NDArray[np.float64]:
    """Je (or Je_W, with the robot's stiffnesses) of every pose (m, 3) stacked: shape (3 m, 7n)."""
    return transfer_matrix(model, poses, weighted=weighted).reshape(-1, model.n_params)


def residual(
    d: npt.NDArray[np.float64], base: Geometry, alpha_cmd: npt.NDArray[np.float64], measured: npt.NDArray[np.float64]
) -> npt.NDArray[np.float64]:
    """Measured minus model-predicted poses for errors ``d``, stacked shape (3 m,) [mm, mm, rad].

    d: (7n,) [rad, mm]; base: supplies the robot and its nominal dimensions; alpha_cmd: (m, n)
    [rad] commanded at each pose; measured: (m, 3) [mm, mm, rad].
    """
    predicted = forward(base.with_errors(d), alpha_cmd, initial=measured)
    return (measured - predicted).reshape(-1)


@dataclass(frozen=True)
class FitResult:
    """One Gauss-Newton run of method "ours". subspace: of its last linearisation."""

    identification: Identification
    subspace: Subspace
    converged: bool
    last_step_mm: float  # largest scaled parameter step of the last iteration [mm]


def fit_ours(
    base: Geometry,
    alpha_cmd: npt.NDArray[np.float64],
    measured: npt.NDArray[np.float64],
    max_iter: int,
    sigma: npt.ArrayLike | None = None,
) -> FitResult:
    """Gauss-Newton of method "ours" (see module doc); reports, does not raise, non-convergence.
    sigma: the pose σ (3,) the rows are weighted by (``measure.pose_weights``; None: the paper's tracker)."""
    n = measured.shape[0]
    w = row_weights(n, sigma)
    rtol = rank_rtol(sigma)
    scale = parameter_scale(base.n_chains)
    d = np.zeros(base.n_params)
    history: list[float] = []
    idf = sub = None
    it = 0
    step_max = np.inf
    model = base.with_errors(d)
    predicted = forward(model, alpha_cmd, initial=measured)  # raises for commands the nominal model cannot reach
    rise = STEP_RISE_RTOL  # 0.0 once a step had to be halved
    for it in range(1, max_iter + 1):
        r: npt.NDArray[np.float64] = (measured - predicted).reshape(-1)
        history.append(float(np.sqrt(np.mean((w * r) ** 2))))
        a = stacked_jacobian(model, predicted, weighted=True) * w[:, None] / scale[None, :]
        idf, pinv, sub = identifiability_of(a, scale, rtol, base.param_names)
        step = (pinv @ (w * r)) / scale
        t, failure = 1.0, None
        for _ in range(STEP_HALVINGS + 1):
            try:
                c_model = base.with_errors(d + t * step)
                c_pred = forward(c_model, alpha_cmd, initial=measured)
            except (WorkspaceError, ValueError) as exc:
                failure, t, rise = exc, 0.5 * t, 0.0
                continue
            failure = None
            if float(np.sqrt(np.mean((w * (measured - c_pred).reshape(-1)) ** 2))) <= history[-1] * (1 + rise):
                break
            t, rise = 0.5 * t, 0.0
        else:
            if failure is not None:
                raise CalibrationError(
                    f"method 'ours': Gauss-Newton diverged at iteration {it} (noise-weighted residual RMS "
                    f"{history[-1]:.4g} σ): {failure}; the measurements do not fit the model: look "
                    f"for outlying rows or a wrong robot description"
                ) from None
            # no descent left along the step: the fit sits at its minimum to working precision
            step_max = 0.0
            break
        d = d + t * step  # t = 1.0: the full step, bit for bit
        model, predicted = c_model, c_pred
        step_max = float(np.max(np.abs(t * step * scale)))
        if step_max < STEP_TOL:
            break
    assert idf is not None and sub is not None
    r = residual(d, base, alpha_cmd, measured).reshape(n, 3)
    rms = _unmeasured_nan(np.sqrt(np.mean(r**2, axis=0)), sigma)
    ident = Identification("ours", d, base.with_errors(d), idf, it, rms, history)
    return FitResult(ident, sub, step_max < STEP_TOL, step_max)


def _unmeasured_nan(rms: npt.NDArray[np.float64], sigma: npt.ArrayLike | None) -> npt.NDArray[np.float64]:
    """A residual RMS per DOF (3,) with NaN for a DOF the instrument does not measure (σ = inf)."""
    if sigma is not None:
        rms = np.where(np.isfinite(np.asarray(sigma, dtype=np.float64)), rms, np.nan)
    return rms


def not_converged(fit: FitResult, max_iter: int) -> CalibrationError:
    h = fit.identification.history
    return CalibrationError(
        f"method 'ours': Gauss-Newton did not converge in {max_iter} iterations: last parameter step "
        f"{fit.last_step_mm:.3g} mm (scaled; tolerance {STEP_TOL:g} mm), noise-weighted residual RMS "
        f"{h[-1]:.4g} σ (first {h[0]:.4g} σ); the measurements do not fit the model: look for outlying rows "
        f"or a wrong robot description"
    )


def as_arrays(*arrays: npt.ArrayLike) -> list[npt.NDArray[np.float64]]:
    return [np.asarray(a, dtype=np.float64) for a in arrays]


@single_threaded
def identify(
    targets: npt.NDArray[np.float64],
    alpha_cmd: npt.NDArray[np.float64],
    measured: npt.NDArray[np.float64],
    method: str = "ours",
    nominal: Geometry | None = None,
    max_iter: int = MAX_ITER,
    sigma: npt.ArrayLike | None = None,
) -> Identification:
    """Identify the robot's 7n errors from measured poses.

    targets: (m, 3) the poses the commands were computed for by the nominal model
    [mm, mm, rad]; alpha_cmd: (m, n) the commands sent [rad]; measured: (m, 3) the tracker's
    poses [mm, mm, rad]. method: ``"paper"`` or ``"ours"`` (see module doc). nominal: the robot's
    nominal geometry (default: the paper's 4RRR), whose chains the commands drive. max_iter: the
    Gauss-Newton cap of ``"ours"``; reaching it without meeting ``STEP_TOL`` raises
    :class:`CalibrationError`. No outlier test here: that is :func:`identify_screened`'s. sigma: the
    σ (3,) [mm, mm, rad] of one measured pose (None: the paper's tracker); a DOF of σ = inf is not
    measured, and no method uses its rows.
    """
    if method not in IDENTIFICATION_METHODS:
        raise InputError(f"method must be one of {', '.join(IDENTIFICATION_METHODS)}, got {method!r}")
    base = nominal if nominal is not None else Geometry.nominal()
    targets, alpha_cmd, measured = as_arrays(targets, alpha_cmd, measured)
    check_command_width(alpha_cmd, base)
    n = targets.shape[0]
    if method == PAPER:
        # Eq. 11 as printed: one unweighted solve about the nominal model at the targets.
        a = stacked_jacobian(base, targets, weighted=False)
        seen = np.ones(3 * n) if sigma is None else np.tile(np.isfinite(np.asarray(sigma, dtype=np.float64)), n)
        a = a * seen[:, None]  # an unmeasured DOF's rows are left out (zero rows change no solve)
        idf, pinv, _ = identifiability_of(a, np.ones(base.n_params), rank_rtol(sigma, weighted=False), base.param_names)
        dx = (measured - forward(base, alpha_cmd, initial=targets)).reshape(-1) * seen
        d = pinv @ dx
        idf = replace(idf, std=_paper_std(pinv, n, sigma))
        try:
            model = base.with_errors(d)
        except InputError as exc:  # e.g. a 6RRR: its near-singular directions take millimetres
            raise CalibrationError(
                f"method 'paper': the one-step unweighted solve gave a geometry that cannot be assembled ({exc}); "
                f"the paper's linearisation does not hold on this robot's errors: use method 'ours'"
            ) from None
        r = residual(d, base, alpha_cmd, measured).reshape(n, 3)
        return Identification(method, d, model, idf, 1, _unmeasured_nan(np.sqrt(np.mean(r**2, axis=0)), sigma))
    fit = fit_ours(base, alpha_cmd, measured, max_iter, sigma)
    if not fit.converged:
        raise not_converged(fit, max_iter)
    return fit.identification


def _paper_std(
    pinv: npt.NDArray[np.float64], n: int, pose_sigma: npt.ArrayLike | None = None
) -> npt.NDArray[np.float64]:
    """Noise propagated through the paper's unweighted pseudo-inverse: sqrt(diag(P Σ Pᵀ)) [rad, mm]
    (an unmeasured DOF's rows are zero in P: their σ counts for nothing)."""
    per_pose = FIT_POSE_SIGMA if pose_sigma is None else np.asarray(pose_sigma, dtype=np.float64)
    sigma = np.tile(np.where(np.isfinite(per_pose), per_pose, 0.0), n)
    cov = (pinv * sigma[None, :] ** 2) @ pinv.T
    return np.sqrt(np.diag(cov))


def predicted_errors(
    model: Geometry, alpha_cmd: npt.NDArray[np.float64], targets: npt.NDArray[np.float64]
) -> npt.NDArray[np.float64]:
    """Pose errors the model predicts for commands (m, n) sent for targets (m, 3): (m, 3) [mm, mm, rad]."""
    return forward(model, alpha_cmd, initial=targets) - targets


# --- methods and robots ---------------------------------------------------------------------

#: Calibration methods of :func:`calibrate`: which identification, and whether IDW of the residuals follows.
#: Compensation method -> (identification method, IDW on top).
COMPENSATION_METHODS = {PAPER: (PAPER, True), GEOMETRIC_METHOD: (OURS, False), GEOMETRIC_IDW_METHOD: (OURS, True)}

#: A robot as the functions below take it: a description or a geometry (its robot).
RobotLike = RobotDescription | Geometry


def robot_of(robot: RobotLike) -> RobotDescription:
    """The robot description of ``robot`` (see :data:`RobotLike`)."""
    return robot.robot if isinstance(robot, Geometry) else expect_robot(robot, "calibration")


def check_command_width(alpha_cmd: npt.NDArray[np.float64], model: Geometry) -> None:
    """Raise :class:`InputError` unless the commands have one column per chain of the model's robot."""
    n = model.n_chains
    if alpha_cmd.ndim != 2 or alpha_cmd.shape[1] != n:
        raise InputError(
            f"alpha_cmd: expected shape (m, {n}), one column per chain of robot {model.robot.name!r} "
            f"({', '.join(alpha_columns(n))}), got {alpha_cmd.shape}"
        )
