"""Identification of the 28 geometric errors from measured poses (SPEC §8, Eq. 11).

Two methods:

- ``"paper"``: one linear least-squares solve of ``δX = Je δd`` about the nominal model,
  unweighted Je, rows in raw mm and rad, minimum-norm over the unidentifiable directions.
- ``"ours"``: full nonlinear least squares, Gauss-Newton on the servo-compliant model
  ``forward(g(d), alpha_cmd)`` (its exact Jacobian is Je_W at the model's settled pose),
  rows weighted by the tracker noise (so mm and rad count for what they are worth),
  parameters scaled to a common size, truncated SVD, iterated to convergence.

Both report the identifiability of the plan: rank, singular values, condition number, the
unidentifiable parameter combinations and the parameter standard deviations from the noise.

The residual ``residual(d, ...)`` is a pure function of the parameter vector.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import numpy.typing as npt

from fourrrr.determinism import single_threaded
from fourrrr.error_model import transfer_matrix
from fourrrr.geometry import IS_ANGLE, N_PARAMS, PARAM_NAMES, PARAM_UNITS, Geometry
from fourrrr.kinematics import forward

TRACKER_SIGMA_MM = 1.06e-3  # per-axis tracker noise, mean of SPEC §6's 1.048 and 1.071 µm [mm]
TRACKER_OFFSET_MM = 100.0  # distance of the second tracker point from the centre [mm]
#: Orientation noise of Eq. 12 from two points `TRACKER_OFFSET_MM` apart [rad].
PHI_SIGMA_RAD = np.sqrt(2.0) * TRACKER_SIGMA_MM / TRACKER_OFFSET_MM
ANGLE_SCALE_MM = 100.0  # an angle error of 1 rad counts as this many mm in the minimum-norm solve [mm/rad]
RANK_RTOL_EXACT = 1e-9  # unweighted solve: only exactly dependent directions (s < this × s_max) are dropped
# Weighted solve: at phi = 0 the 8 directions dbeta/dL3 ~ dXO/dYO are seen only through the tiny
# settled phi (s ~ 1e-6 s_max, noise-dominated); the 20 others reach ~1e-3, a full-rank varied-phi
# plan ~7e-4. Cut in the gap.
RANK_RTOL_WEIGHTED = 1e-4
MAX_ITER = 20
STEP_TOL = 1e-10  # stop when the scaled parameter step is below this [mm]

METHODS = ("paper", "ours")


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
class Identification:
    """Result of an identification.

    errors: the identified 28-vector [rad, mm]; geometry: the calibrated model.
    residual_rms: RMS of the pose residuals after the fit, per DOF (3,) [mm, mm, rad].
    """

    method: str
    errors: npt.NDArray[np.float64]
    geometry: Geometry
    identifiability: Identifiability
    iterations: int
    residual_rms: npt.NDArray[np.float64]
    history: list[float] = field(default_factory=list)

    def report(self) -> str:
        """Human-readable identification report (Table IV style plus identifiability)."""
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


def _identifiability(a: npt.NDArray[np.float64], col_scale: npt.NDArray[np.float64],
                     rtol: float) -> tuple[Identifiability, npt.NDArray[np.float64]]:
    """SVD of the (weighted, column-scaled) matrix ``a`` (3n, 28). Returns the report and its pseudo-inverse."""
    u, s, vt = np.linalg.svd(a, full_matrices=True)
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
    return idf, pinv


@single_threaded
def identify(
    targets: npt.NDArray[np.float64],
    alpha_cmd: npt.NDArray[np.float64],
    measured: npt.NDArray[np.float64],
    method: str = "ours",
    nominal: Geometry | None = None,
) -> Identification:
    """Identify the 28 errors from measured poses.

    targets: (n, 3) the poses the commands were computed for by the nominal model
    [mm, mm, rad]; alpha_cmd: (n, 4) the commands sent [rad]; measured: (n, 3) the tracker's
    poses [mm, mm, rad]. method: ``"paper"`` or ``"ours"`` (see module doc).
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    base = nominal if nominal is not None else Geometry.nominal()
    targets = np.asarray(targets, dtype=np.float64)
    alpha_cmd = np.asarray(alpha_cmd, dtype=np.float64)
    measured = np.asarray(measured, dtype=np.float64)
    n = targets.shape[0]
    if method == "paper":
        # Eq. 11 as printed: one unweighted solve about the nominal model at the targets.
        a = stacked_jacobian(base, targets, weighted=False)
        idf, pinv = _identifiability(a, np.ones(N_PARAMS), RANK_RTOL_EXACT)
        dx = (measured - forward(base, alpha_cmd, initial=targets)).reshape(-1)
        d = pinv @ dx
        idf = replace(idf, std=_paper_std(pinv, n))
        r = residual(d, base, alpha_cmd, measured).reshape(n, 3)
        return Identification(method, d, base.with_errors(d), idf, 1, np.sqrt(np.mean(r ** 2, axis=0)))

    w = row_weights(n)
    scale = parameter_scale()
    d = np.zeros(N_PARAMS)
    history: list[float] = []
    idf = None
    it = 0
    for it in range(1, MAX_ITER + 1):
        model = base.with_errors(d)
        predicted = forward(model, alpha_cmd, initial=measured)
        r = (measured - predicted).reshape(-1)
        history.append(float(np.sqrt(np.mean((w * r) ** 2))))
        a = stacked_jacobian(model, predicted, weighted=True) * w[:, None] / scale[None, :]
        idf, pinv = _identifiability(a, scale, RANK_RTOL_WEIGHTED)
        step = (pinv @ (w * r)) / scale
        d = d + step
        if np.max(np.abs(step * scale)) < STEP_TOL:
            break
    assert idf is not None
    r = residual(d, base, alpha_cmd, measured).reshape(n, 3)
    return Identification(method, d, base.with_errors(d), idf, it, np.sqrt(np.mean(r ** 2, axis=0)), history)


def _paper_std(pinv: npt.NDArray[np.float64], n: int) -> npt.NDArray[np.float64]:
    """Noise propagated through the paper's unweighted pseudo-inverse: sqrt(diag(P Σ Pᵀ)) [rad, mm]."""
    sigma = 1.0 / row_weights(n)
    cov = (pinv * sigma[None, :] ** 2) @ pinv.T
    return np.sqrt(np.diag(cov))


def predicted_errors(model: Geometry, alpha_cmd: npt.NDArray[np.float64],
                     targets: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Pose errors the model predicts for commands sent for targets: (n, 3) [mm, mm, rad]."""
    return forward(model, alpha_cmd, initial=targets) - targets


def minimum_poses(targets: npt.NDArray[np.float64]) -> int:
    """Fewest poses a plan needs: its number of identifiable parameters (20 at a single
    orientation, where dbeta/dL3 merge with dXO/dYO; 28 with phi varied)."""
    phi = np.asarray(targets, dtype=np.float64)[:, 2]
    return 20 if np.ptp(phi) < 1e-9 else N_PARAMS


#: CLI methods: which identification, and whether IDW of the residuals follows.
COMPENSATION_METHODS = {"paper": ("paper", True), "geometric": ("ours", False), "geometric+idw": ("ours", True)}


@single_threaded
def calibrate(targets: npt.NDArray[np.float64], alpha_cmd: npt.NDArray[np.float64], measured: npt.NDArray[np.float64],
              method: str = "geometric+idw", nominal: Geometry | None = None):
    """Identify and build the compensator of a method: ``paper`` (the paper's linear
    identification + IDW), ``geometric`` (ours) or ``geometric+idw`` (ours + IDW).

    Returns (compensator, identification).
    """
    from fourrrr.compensation import GeometricCompensator, IDWCompensator

    try:
        ident_method, with_idw = COMPENSATION_METHODS[method]
    except KeyError:
        raise ValueError(f"method must be one of {', '.join(COMPENSATION_METHODS)}, got {method!r}") from None
    ident = identify(targets, alpha_cmd, measured, ident_method, nominal)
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
        raise ValueError(f"budget must be in 1..{cand.shape[0]} (number of candidates), got {budget}")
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
