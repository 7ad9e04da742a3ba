"""The weighted, scaled identification matrix of a plan, and the optimal design built on it.

Every pose contributes the three rows (δx, δy, δφ) of Je_W (the servo-compliant error-transfer
matrix), each divided by the noise σ the fit weights it with, and each column scaled so that rad
and mm count alike. The geometric fit (``fourrrr.calibration``) solves with this matrix, and the
D-optimal plan (:func:`select_poses`) maximises its information: both must weight alike.

The I-optimal plan (:func:`select_poses_integrated`) is for what a user of the compensated robot
sees: the variance of the *predicted* pose error over a region of targets, for the geometry and a
reducer's periodic joint error, averaged over every period the learned model looks for (the
period is not known before the data are), with the fit's ridge as the prior information.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from fourrrr.errors import InputError
from fourrrr.measure.tracker import TRACKER_OFFSET_MM, orientation_sigma_rad
from fourrrr.model.description import paper_robot
from fourrrr.model.error_model import transfer_matrix
from fourrrr.model.geometry import Geometry, is_angle
from fourrrr.model.joint_basis import (
    PERIOD_COUNTS,
    PERIOD_HARMONICS,
    FourierFeatures,
    PeriodicFeatures,
    joint_error_columns,
)
from fourrrr.model.kinematics import inverse

# The fit's row weight σ (x and y alike): SPEC §6's per-axis tracker noise (TRACKER_SIGMA_X_MM,
# TRACKER_SIGMA_Y_MM: 1.048 and 1.071 µm) rounded to one value. It is not the tracker's noise but the
# weighting every calibration and trained model of the project was computed with, so it stays; the
# outlier test judges against the tracker's own constants.
FIT_WEIGHT_SIGMA_MM = 1.06e-3  # [mm]
#: The fit's orientation weight σ: Eq. 12's noise from two points `TRACKER_OFFSET_MM` apart [rad].
FIT_WEIGHT_PHI_RAD = orientation_sigma_rad(FIT_WEIGHT_SIGMA_MM, TRACKER_OFFSET_MM)
#: The fit's weights 1/σ of one pose's rows (δx, δy, δφ) [1/mm, 1/mm, 1/rad], and their σ [mm, mm, rad].
FIT_ROW_WEIGHTS = np.array([1.0 / FIT_WEIGHT_SIGMA_MM, 1.0 / FIT_WEIGHT_SIGMA_MM, 1.0 / FIT_WEIGHT_PHI_RAD])
FIT_POSE_SIGMA = 1.0 / FIT_ROW_WEIGHTS
ANGLE_SCALE_MM = 100.0  # an angle error of 1 rad counts as this many mm in the minimum-norm solve [mm/rad]
# Rank cut of the weighted, scaled matrix: at phi = 0 the 8 directions dbeta/dL3 ~ dXO/dYO are seen
# only through the tiny settled phi (s ~ 1e-6 s_max, noise-dominated); the 20 others reach ~1e-3, a
# full-rank varied-phi plan ~7e-4. Cut in the gap.
RANK_RTOL_WEIGHTED = 1e-4
# The prior information of the I-optimal design: the joint re-identification's ridge toward the
# geometric calibration (scaled geometry) and toward zero (joint-error coefficients), in the units
# of design_blocks' columns (calibration.reidentify's REID_RIDGE_GEOM and REID_RIDGE_EPS; a test
# holds them equal)
DESIGN_RIDGE_GEOM = 0.1
DESIGN_RIDGE_COEF = 1.0


def parameter_scale(n_chains: int | None = None) -> npt.NDArray[np.float64]:
    """Column scaling that brings rad and mm to one size: angles × ``ANGLE_SCALE_MM``. Shape (7n,)
    for ``n_chains`` chains (default: the paper's robot's)."""
    n = paper_robot().n_chains if n_chains is None else n_chains
    return np.where(is_angle(n), ANGLE_SCALE_MM, 1.0)


def pose_weights(sigma: npt.ArrayLike | None = None) -> npt.NDArray[np.float64]:
    """The weights 1/σ of one pose's rows (δx, δy, δφ), shape (3,) [1/mm, 1/mm, 1/rad]: for the pose σ
    ``sigma`` (3,) [mm, mm, rad] an instrument gives (``inf`` for a DOF it does not measure: weight 0),
    or, for None (the paper's tracker), ``FIT_ROW_WEIGHTS`` itself."""
    if sigma is None:
        return FIT_ROW_WEIGHTS.copy()
    s = np.asarray(sigma, dtype=np.float64)
    if s.shape != (3,) or not np.all(s > 0):
        raise InputError(f"sigma: expected three positive σ (x [mm], y [mm], phi [rad]), got {sigma!r}")
    return 1.0 / s


def row_weights(n_poses: int, sigma: npt.ArrayLike | None = None) -> npt.NDArray[np.float64]:
    """Noise weights 1/σ for stacked rows (δx, δy, δφ per pose), shape (3 n,) [1/mm, 1/mm, 1/rad]
    (``sigma`` as :func:`pose_weights`)."""
    return np.tile(pose_weights(sigma), n_poses)


def observability_o1(a: npt.NDArray[np.float64], n_poses: int) -> float:
    """Borm & Menq's observability index O1 = (s_1 ... s_r)^(1/r) / sqrt(m) of a stacked,
    weighted and scaled identification matrix ``a`` (3 m, 7n), over its nonzero singular values."""
    s = np.linalg.svd(a, compute_uv=False)
    s = s[s > RANK_RTOL_WEIGHTED * s[0]]
    return float(np.exp(np.mean(np.log(s))) / np.sqrt(n_poses))


def design_blocks(
    candidates: npt.NDArray[np.float64], model: Geometry | None = None, joint_harmonics: int = 0
) -> npt.NDArray[np.float64]:
    """Noise-weighted, scaled Je_W of each candidate pose (k, 3) [mm, mm, rad], shape (k, 3, 7n) for the
    model's n chains (default: the paper's nominal robot). ``joint_harmonics`` h > 0 appends the
    columns of a per-chain joint error on a half-range Fourier basis of h harmonics over the
    candidates' link angles (``model.joint_basis.FourierFeatures``, what the learned model
    identifies beside the geometry), per unit of its coefficients (EPS_SCALE_RAD, as the fit
    scales them): shape (k, 3, 7n + 2 n h)."""
    model = model if model is not None else Geometry.nominal()
    geo, offsets = _weighted_columns(candidates, model)
    if joint_harmonics <= 0:
        return geo
    alpha = _link_angles(candidates, model)
    phi = FourierFeatures.from_angles(alpha, joint_harmonics)(alpha)
    return np.concatenate([geo, joint_error_columns(offsets, phi)], axis=-1)


def _weighted_columns(
    candidates: npt.NDArray[np.float64], model: Geometry
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """The noise-weighted Je_W of candidates (k, 3): its scaled geometric columns (k, 3, 7n) and,
    unscaled, the joint offsets' columns (k, 3, n) that carry a joint error to the pose."""
    jj = transfer_matrix(model, candidates, weighted=True) * row_weights(1)[None, :, None]
    return jj / parameter_scale(model.n_chains)[None, None, :], jj[:, :, model.dalpha_index]


def _link_angles(candidates: npt.NDArray[np.float64], model: Geometry) -> npt.NDArray[np.float64]:
    """The link angles alpha + dalpha at candidates (k, 3): what a joint-error basis reads, (k, n) [rad]."""
    return inverse(model, candidates) + model.dalpha[None, :]


def select_poses(
    candidates: npt.ArrayLike, budget: int, model: Geometry | None = None, joint_harmonics: int = 0
) -> npt.NDArray[np.float64]:
    """Greedy D-optimal plan: ``budget`` poses of ``candidates`` (k, 3) [mm, mm, rad] that
    maximise log det of the information matrix AᵀA (the product of the squared singular
    values, i.e. the observability index O1 to the power 2r). Each step adds the candidate
    of largest gain ``log det(I + A_i M⁻¹ A_iᵀ)`` (matrix determinant lemma); a pose may be
    chosen once. Deterministic. Returns (budget, 3). model: the geometry the information is of
    (default: the paper's nominal robot; a robot of n chains has 7n parameters); joint_harmonics:
    the information is also of a per-chain joint error of that many harmonics (:func:`design_blocks`;
    D-optimality does not depend on how the parameters are scaled; the greedy start's tiny ridge does,
    a little, so the joint error counts in the fit's unit of its coefficients).
    """
    cand = np.asarray(candidates, dtype=np.float64).reshape(-1, 3)
    if not 1 <= budget <= cand.shape[0]:
        raise InputError(f"budget must be in 1..{cand.shape[0]} (number of candidates), got {budget}")
    blocks = design_blocks(cand, model, joint_harmonics)
    # A tiny ridge keeps M invertible while fewer than 7n directions are covered.
    info = 1e-9 * np.mean(np.einsum("kij,kij->k", blocks, blocks)) * np.eye(blocks.shape[2])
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


def period_blocks(
    candidates: npt.NDArray[np.float64],
    model: Geometry,
    period_counts: tuple[int, ...] = PERIOD_COUNTS,
    harmonics: int = max(PERIOD_HARMONICS),
) -> npt.NDArray[np.float64]:
    """:func:`design_blocks` of the geometry and a per-chain joint error on the harmonics of each
    reducer period 360°/N, N of ``period_counts``: shape (K, k, 3, 7n + 2 n harmonics) for K periods
    and k candidates (k, 3) [mm, mm, rad]."""
    geo, offsets = _weighted_columns(candidates, model)
    alpha = _link_angles(candidates, model)
    out = [
        np.concatenate([geo, joint_error_columns(offsets, PeriodicFeatures.of_count(n, harmonics)(alpha))], -1)
        for n in period_counts
    ]
    return np.stack(out)


def select_poses_integrated(
    candidates: npt.ArrayLike,
    budget: int,
    model: Geometry | None = None,
    period_counts: tuple[int, ...] = PERIOD_COUNTS,
    harmonics: int = max(PERIOD_HARMONICS),
) -> npt.NDArray[np.float64]:
    """Greedy I-optimal plan: ``budget`` poses of ``candidates`` (k, 3) [mm, mm, rad] that minimise
    the mean variance of the predicted x and y error over the candidates themselves (the region the
    plan is for), averaged over the joint-error bases of :func:`period_blocks`, with the fit's ridge
    (``DESIGN_RIDGE_*``) as prior information. Each step adds the candidate that lowers it most,
    ``tr(W M⁻¹ Aᵢᵀ (I + Aᵢ M⁻¹ Aᵢᵀ)⁻¹ Aᵢ M⁻¹)`` per basis (Woodbury); a pose may be chosen once.
    Deterministic. Returns (budget, 3). model: the geometry the information is of (default: the
    paper's nominal robot)."""
    cand = np.asarray(candidates, dtype=np.float64).reshape(-1, 3)
    if not 1 <= budget <= cand.shape[0]:
        raise InputError(f"budget must be in 1..{cand.shape[0]} (number of candidates), got {budget}")
    model = model if model is not None else Geometry.nominal()
    a = period_blocks(cand, model, period_counts, harmonics)  # (K, k, 3, p)
    n_bases, k, _, p = a.shape
    xy = a[:, :, :2, :].reshape(n_bases, 2 * k, p)
    w = np.einsum("bri,brj->bij", xy, xy) / k  # (K, p, p): the region's x, y prediction weight
    n_geo = 7 * model.n_chains
    prior = np.concatenate([np.full(n_geo, DESIGN_RIDGE_GEOM), np.full(p - n_geo, DESIGN_RIDGE_COEF)])
    m_inv = np.broadcast_to(np.diag(1.0 / prior), (n_bases, p, p)).copy()
    flat = a.reshape(n_bases, 3 * k, p)
    free = np.ones(k, dtype=bool)
    chosen: list[int] = []
    for _ in range(budget):
        b = (flat @ m_inv).reshape(n_bases, k, 3, p)  # A_i M⁻¹
        # batched matmuls (BLAS), not einsum's loops: 20-30 % of the plan's time; the same poses chosen
        # on every shipped robot (the sums' last bits may differ, the ranking did not)
        s = np.eye(3) + b @ a.swapaxes(-1, -2)
        bw = (b.reshape(n_bases, 3 * k, p) @ w).reshape(n_bases, k, 3, p)
        bwb = bw @ b.swapaxes(-1, -2)
        gain = np.einsum("bkij,bkji->k", np.linalg.inv(s), bwb)
        gain[~free] = -np.inf
        i = int(np.argmax(gain))
        chosen.append(i)
        free[i] = False
        bi = b[:, i]  # (K, 3, p)
        m_inv = m_inv - np.einsum("bip,biq->bpq", bi, np.linalg.solve(s[:, i], bi))
    return cand[chosen]
