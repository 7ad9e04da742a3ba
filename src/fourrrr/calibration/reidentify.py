"""Re-identification of the geometry jointly with a linear per-chain joint error.

A geometric calibration run on data with periodic joint errors absorbs part of them into wrong
(mm-sized) geometric parameters, and relative to that model the residual is no longer a function of
the joint angles alone (measured: 30 µm of misfit on robot ``paper#0``). :func:`reidentify` fits the
geometry together with a linear joint-error term ``eps_n = Φ_n(alpha_n) c_n`` on a basis Φ of each
chain's angle, so that what is left is.

The fit is a damped, robust Gauss-Newton on the *true* (nonlinear) objective

    J(θ) = Σ_poses ρ(‖r_i(θ)‖ / s) s² + Σ_k λ_k (θ_k − θ0_k)²,

r_i the pose residual in noise units (1/σ per DOF), ρ Huber's loss on the pose's residual norm
(a servo slip is an outlier, not a fact about the geometry), s a robust (MAD) scale, θ0 the
starting geometric calibration and zero joint error. Each step is halved until J decreases; the
loop stops when J changes by less than :data:`REID_REL_TOL` of itself or the step is negligible.
Measured on the paper-no-backlash preset (robot 0, 48 .. 1,600 poses): the undamped, barely regularised loop
this replaces diverged along the directions a phi = 0 plan barely constrains (per-chain joint
offsets of 8 mrad against a true ~1.5) and reported its *linearised* misfit, hiding it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import numpy.typing as npt

from fourrrr.calibration.identifiability import rank_rtol
from fourrrr.calibration.identification import check_command_width
from fourrrr.measure import parameter_scale, row_weights
from fourrrr.model import forward
from fourrrr.model.error_model import transfer_matrix
from fourrrr.model.geometry import Geometry
from fourrrr.model.joint_basis import EPS_SCALE_RAD as EPS_SCALE_RAD  # the coefficients' unit, re-exported
from fourrrr.model.joint_basis import joint_error_columns

REID_MAX_ITER = 40  # Gauss-Newton iterations at most [-]
# Tikhonov weight on the scaled geometric parameters' change from the start (noise units): it holds
# what the plan does not constrain (1e-4 let dL3 run to -162 mm on a noisy paper48 campaign); 1
# held the constrained ones too near the start's absorbed errors (bias on P1..P8 of paper#0/#1 at
# 12 harmonics 4.4 / 5.4 µm, against 3.7 / 2.2 at 0.1 and alike at 0.01)
REID_RIDGE_GEOM = 0.1
# and along the geometric directions the plan cannot see at all (its null space at the start, e.g.
# dbeta and dL3 merged with dXO and dYO at one orientation): held hard, since only second-order
# effects reach them (with 0.1 alone they drifted 4.8 mm on 100 scattered noisy poses)
REID_RIDGE_NULL = 1e4
# Tikhonov weight on the joint-error coefficients [per unit of EPS_SCALE_RAD, noise units]; 0.1 .. 10
# gave the same held-out error on the paper-no-backlash preset, 1e-3 let unconstrained directions run to mrad
REID_RIDGE_EPS = 1.0
REID_REL_TOL = 1e-9  # converged: the objective fell by less than this fraction of itself [-]
REID_STEP_TOL = 1e-9  # converged: the largest scaled parameter step is below this [mm]
REID_HALVINGS = 30  # step halvings before a step is declared not to descend [-]
REID_MAX_STEP_MM = 0.5  # largest scaled geometric step tried in one iteration [mm]
REID_MAX_STEP_COEF = 5.0  # largest joint-error coefficient step tried in one iteration [EPS_SCALE_RAD]
HUBER_K = 2.0  # Huber threshold on a pose's residual norm / sqrt(3), in robust-scale units [-]
# median of a chi(3)/sqrt(3) variable (a Gaussian pose residual's RMS over its 3 DOF) per sigma [-]
CHI3_MEDIAN_PER_SIGMA = 0.888


class JointBasis(Protocol):
    """A basis of functions of each chain's joint angle: (..., n) [rad] -> (..., n, width)."""

    @property
    def width(self) -> int: ...

    def __call__(
        self, alpha: npt.NDArray[np.float64], direction: npt.NDArray[np.float64] | None = None
    ) -> npt.NDArray[np.float64]: ...


ITERATION_LIMIT = "iteration limit"  # how a fit that ran out of iterations records its stop


@dataclass(frozen=True)
class Reidentification:
    """What :func:`reidentify` found.

    coef: (n, width) joint-error coefficients per chain [EPS_SCALE_RAD]; fit_rms: RMS residual of
    the final model in noise units (the true nonlinear residual, not a linearised prediction);
    covariance: (7n + n width,) ² of the parameters (scaled geometric errors [mm], then coef),
    the robust noise scale squared times the inverse of the regularised normal matrix; residuals:
    (m, 3) final pose residuals [mm, mm, rad]; pose_weights: (m,) the Huber weights (1: an
    ordinary pose; below 1: down-weighted as an outlier); stop: why the loop ended.
    """

    geometry: Geometry
    coef: npt.NDArray[np.float64]
    fit_rms: float
    iterations: int
    stop: str = ""
    scale: float = 1.0
    covariance: npt.NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 0)))
    residuals: npt.NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    pose_weights: npt.NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    history: tuple[float, ...] = ()

    @property
    def converged(self) -> bool:
        """False when the fit stopped at its iteration limit, still moving (its parameters are not settled)."""
        return not self.stop.startswith(ITERATION_LIMIT)

    def to_dict(self) -> dict:
        """The stopping rule's record (for a model file's metadata)."""
        return {
            "iterations": self.iterations,
            "stop": self.stop,
            "fit_rms": self.fit_rms,
            "robust_scale": self.scale,
            "objective": list(self.history),
            "outlier_poses": int(np.sum(self.pose_weights < 1.0)),
        }


def pose_jacobian(
    model: Geometry,
    poses: npt.NDArray[np.float64],
    phi: npt.NDArray[np.float64],
    transfer: npt.NDArray[np.float64] | None = None,
) -> npt.NDArray[np.float64]:
    """d pose / d θ at poses (m, 3) [mm, mm, rad], θ = (scaled geometric errors, coef), for basis
    values phi (m, n, width): shape (m, 3, 7n + n width) [mm or rad per unit of θ]. transfer: the
    model's servo-weighted Je at those poses, (m, 3, 7n), where the caller has it already."""
    scale = parameter_scale(model.n_chains)
    jj = transfer_matrix(model, poses, weighted=True) if transfer is None else transfer
    je = joint_error_columns(jj[:, :, model.dalpha_index], phi)
    return np.concatenate([jj / scale[None, None, :], je], axis=-1)


def joint_error(phi: npt.NDArray[np.float64], coef: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """The linear joint error ``eps_n = EPS_SCALE_RAD * Φ_n c_n`` from basis values phi (m, n, width)
    and coefficients (n, width) [EPS_SCALE_RAD]: shape (m, n) [rad]."""
    return EPS_SCALE_RAD * np.einsum("ncf,cf->nc", phi, coef)


def joint_error_prediction(
    model: Geometry,
    coef: npt.NDArray[np.float64],
    features: JointBasis,
    alpha_cmd: npt.NDArray[np.float64],
    initial: npt.ArrayLike | None,
    direction: npt.NDArray[np.float64] | None = None,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Where commands (m, n) [rad] land on ``model`` with the joint error of ``coef`` added at the
    link angle ``alpha_cmd + dalpha``, each joint having approached in ``direction`` (m, n) (a
    direction-dependent basis needs it): (basis values (m, n, width), poses (m, 3) [mm, mm, rad])."""
    link = alpha_cmd + model.dalpha[None, :]
    # a basis of the angle alone may take no direction (the JointBasis protocol before the backlash column)
    phi = features(link) if direction is None else features(link, direction)
    return phi, forward(model, alpha_cmd + joint_error(phi, coef), initial=initial)


def pose_rms(r: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """RMS over the 3 DOF of each pose's residual (m, 3) (noise units): shape (m,)."""
    return np.sqrt(np.sum(r**2, axis=1) / 3.0)


def huber_weights(u: npt.NDArray[np.float64], k: float = HUBER_K) -> npt.NDArray[np.float64]:
    """IRLS weights ψ(u)/u of Huber's loss at |u| (scale units), same shape."""
    a = np.abs(u)
    return np.where(a <= k, 1.0, k / np.maximum(a, 1e-300))


def huber_loss(u: npt.NDArray[np.float64], k: float = HUBER_K) -> npt.NDArray[np.float64]:
    """Huber's ρ(u) (u²/2 inside k, linear beyond), same shape."""
    a = np.abs(u)
    return np.where(a <= k, 0.5 * a**2, k * a - 0.5 * k**2)


def robust_scale(r: npt.NDArray[np.float64]) -> float:
    """MAD scale of the per-pose residual norms / sqrt(3) (r: (m, 3) noise units), floored at 1e-12."""
    return max(float(np.median(pose_rms(r))) / CHI3_MEDIAN_PER_SIGMA, 1e-12)  # so that a Gaussian reads 1


def reidentify(
    start: Geometry,
    alpha_cmd: npt.NDArray[np.float64],
    measured: npt.NDArray[np.float64],
    features: JointBasis,
    iterations: int = REID_MAX_ITER,
    ridge_geom: float = REID_RIDGE_GEOM,
    ridge_eps: float = REID_RIDGE_EPS,
    *,
    noise: npt.NDArray[np.float64] | None = None,
    robust: bool = True,
    direction: npt.NDArray[np.float64] | None = None,
) -> Reidentification:
    """Geometry identified jointly with a linear per-chain joint error.

    Model: ``measured = forward(g(d), alpha_cmd + eps(alpha_cmd + dalpha))``, eps_n = Φ_n c_n.
    alpha_cmd: (m, n) [rad] for the n chains of ``start``'s robot; measured: (m, 3) [mm, mm, rad].
    noise: (3,) σ per DOF [mm, mm, rad] the rows are weighted by (default: the fit's tracker-noise
    weights, ``measure.row_weights``). Ridge toward ``start`` (geometry) and zero (coef), so the
    directions the plan does not constrain stay at the geometric calibration; Huber-robust unless
    ``robust`` is False. direction: (m, n) each joint's approach direction to the pose
    (``model.joint_basis.approach_direction``), which a basis with the backlash column reads. See the
    module doc for the objective and the stopping rule.
    """
    alpha_cmd = np.asarray(alpha_cmd, dtype=np.float64)
    measured = np.asarray(measured, dtype=np.float64)
    check_command_width(alpha_cmd, start)
    scale = parameter_scale(start.n_chains)
    w = row_weights(1) if noise is None else 1.0 / np.asarray(noise, dtype=np.float64)
    nc, nf = start.n_chains, features.width
    theta0 = np.concatenate([start.errors * scale, np.zeros(nc * nf)])
    pen = np.diag(np.concatenate([np.full(scale.size, ridge_geom), np.full(nc * nf, ridge_eps)]))

    def state(theta: npt.NDArray[np.float64]):
        model = start.with_errors(theta[: scale.size] / scale)
        phi, pred = joint_error_prediction(
            model, theta[scale.size :].reshape(nc, nf), features, alpha_cmd, measured, direction
        )
        return model, phi, pred, (measured - pred) * w[None, :]

    def omega_of(r: npt.NDArray[np.float64], s: float) -> npt.NDArray[np.float64]:
        """The poses' Huber weights at scale s (all 1 when not robust), shape (m,)."""
        return huber_weights(pose_rms(r) / s) if robust else np.ones(len(r))

    def objective(r: npt.NDArray[np.float64], theta: npt.NDArray[np.float64], s: float) -> float:
        u = pose_rms(r) / s
        data = float(np.sum(huber_loss(u))) * 2.0 * 3.0 * s**2 if robust else float(np.sum(r**2))
        d = theta - theta0
        return data + float(d @ pen @ d)

    theta = theta0.copy()
    model, phi, pred, r = state(theta)
    jg = pose_jacobian(model, pred, phi)[:, :, : scale.size] * w[None, :, None]
    sv, vt = np.linalg.svd(jg.reshape(-1, scale.size), full_matrices=False)[1:]
    # (k, 7n) unit directions of the scaled geometry (phi unmeasured: the position-only cut, as identify's)
    null = vt[sv <= rank_rtol(noise) * sv[0]]
    pen[: scale.size, : scale.size] += REID_RIDGE_NULL * null.T @ null
    s = robust_scale(r) if robust else 1.0
    j = objective(r, theta, s)
    history = [j]
    stop, it = f"{ITERATION_LIMIT} ({iterations})", 0
    for it in range(1, iterations + 1):  # noqa: B007 - `it` is the iteration count reported after the loop
        omega = omega_of(r, s)
        a = pose_jacobian(model, pred, phi) * w[None, :, None]
        aw = a * np.sqrt(omega)[:, None, None]
        aw2, rw = aw.reshape(-1, aw.shape[-1]), (r * np.sqrt(omega)[:, None]).reshape(-1)
        step = np.linalg.solve(aw2.T @ aw2 + pen, aw2.T @ rw - pen @ (theta - theta0))
        # a trust region: a step larger than the robot's errors could be is cut to that size before
        # any halving (a wild candidate costs forward's slow fallback solver, not only a rejection)
        big = max(
            float(np.max(np.abs(step[: scale.size]))) / REID_MAX_STEP_MM,
            float(np.max(np.abs(step[scale.size :]), initial=0.0)) / REID_MAX_STEP_COEF,
            1.0,
        )
        t = 1.0 / big
        for _ in range(REID_HALVINGS):
            cand = theta + t * step
            c_model, c_phi, c_pred, c_r = state(cand)
            c_j = objective(c_r, cand, s)
            if c_j <= j:
                break
            t *= 0.5
        else:
            stop = "no descent along the Gauss-Newton step (converged to working precision)"
            break
        small = np.max(np.abs(t * step[: scale.size])) < REID_STEP_TOL
        rel = (j - c_j) / max(j, 1e-300)
        theta, model, phi, pred, r, j = cand, c_model, c_phi, c_pred, c_r, c_j
        history.append(j)
        if robust:  # the scale follows the residuals; the objective is re-read at the new scale
            s = robust_scale(r)
            j = objective(r, theta, s)
        if rel < REID_REL_TOL or small:
            stop = (
                f"objective changed by {rel:.1e} of itself (< {REID_REL_TOL:g})"
                if not small
                else "step below tolerance"
            )
            break
    omega = omega_of(r, s)
    a = pose_jacobian(model, pred, phi) * w[None, :, None] * np.sqrt(omega)[:, None, None]
    a2 = a.reshape(-1, a.shape[-1])
    cov = s**2 * np.linalg.inv(a2.T @ a2 + pen)
    fit = float(np.sqrt(np.mean(r**2)))
    coef = theta[scale.size :].reshape(nc, nf)
    return Reidentification(
        model, coef, fit, it, stop, s, cov, (measured - pred), omega, tuple(float(v) for v in history)
    )
