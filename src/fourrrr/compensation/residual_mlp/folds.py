"""The cross-validation's folds and left-out residuals (see ``selection``'s module doc for the scores).

Whole targets are left out together (a target measured several times with all its repeats):
:func:`target_groups` names them, :func:`target_folds` deals them into seeded folds,
:func:`fold_count` says how many folds a plan close to its minimum allows, and :func:`cv_rows` picks a
seeded subsample of :data:`CV_MAX_TARGETS` targets from a large campaign. The left-out residuals of a
linear candidate come from its fit on every pose (:func:`press_residuals`, :func:`loo_residuals`: the
hat-matrix identity), those of geometric + IDW from the IDW of the other targets
(:func:`idw_loo_residuals`).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from fourrrr.calibration import Reidentification
from fourrrr.calibration.reidentify import pose_jacobian
from fourrrr.compensation.idw import IDW_DENSE_MAX_POINTS, IDWCompensator, idw
from fourrrr.compensation.residual_mlp.features import JointFeatures
from fourrrr.model import forward

CV_FOLDS = 5  # folds of the MLP's paired cross-validation [-]
# past this many distinct targets the selection scores a seeded subsample of them (whole targets):
# the choice of capacity needs the scores' differences, which 1,000 targets resolve to a few per cent
# (their standard errors are recorded), and every candidate's fit and fold would otherwise grow
# with the campaign (a 10^4-row campaign took 6 minutes)
CV_MAX_TARGETS = 1000  # [-]


def target_groups(targets: npt.NDArray[np.float64]) -> npt.NDArray[np.int64]:
    """Group index (m,) of each row's target (m, 3): repeats of a target share one."""
    _, group = np.unique(np.asarray(targets), axis=0, return_inverse=True)
    return np.asarray(group, dtype=np.int64).reshape(-1)


def cv_rows(targets: npt.NDArray[np.float64], seed: int, limit: int | None = None) -> npt.NDArray[np.int64] | None:
    """Rows (k,) of a seeded subsample of ``limit`` (default :data:`CV_MAX_TARGETS`) whole targets of
    ``targets`` (m, 3), in their order; None where there are no more targets than that (the
    selection then scores them all)."""
    limit = CV_MAX_TARGETS if limit is None else int(limit)
    group = target_groups(targets)
    n = int(group.max()) + 1
    if n <= limit:
        return None
    keep = np.zeros(n, dtype=bool)
    keep[np.random.default_rng(seed).choice(n, limit, replace=False)] = True
    return np.flatnonzero(keep[group])


def fold_count(n_targets: int, needed: int, k: int = CV_FOLDS) -> int | None:
    """Folds so that every training fold keeps ``needed`` distinct targets of ``n_targets``: ``k``,
    or more (up to leave-one-out) on a plan close to its minimum; None: no fold can be held out."""
    if n_targets - needed < 1:
        return None
    return max(k, -(-n_targets // (n_targets - needed)))


def target_folds(targets: npt.NDArray[np.float64], k: int, seed: int) -> list[npt.NDArray[np.int64]]:
    """Row indices of ``k`` folds, whole targets (m, 3) per fold, seeded; fewer folds than targets."""
    group = target_groups(targets)
    n_groups = int(group.max()) + 1
    k = max(2, min(k, n_groups))
    order = np.random.default_rng(seed).permutation(n_groups)
    fold_of_group = np.empty(n_groups, dtype=np.int64)
    fold_of_group[order] = np.arange(n_groups) % k
    return [np.flatnonzero(fold_of_group[group] == f) for f in range(k)]


def loo_residuals(
    a: npt.NDArray[np.float64],
    m_inv: npt.NDArray[np.float64],
    e: npt.NDArray[np.float64],
    groups: npt.NDArray[np.int64],
    batched: bool = True,
) -> npt.NDArray[np.float64]:
    """Leave-one-target-out residuals ``(I - H_gg)^-1 e_g`` of a regularised least-squares fit: a
    (m, 3, p) its weighted Jacobian, m_inv (p, p) the inverse of its regularised normal matrix, e
    (m, 3) its weighted residuals, groups (m,) each row's target; shape (m, 3). Where every target
    has as many rows, one batched solve (``batched``), else a solve per target."""
    sizes = np.bincount(groups)
    out = np.empty_like(e)
    if batched and bool(np.all(sizes == sizes[0])):
        k = int(sizes[0])
        order = np.argsort(groups, kind="stable")  # each target's rows side by side
        ag = a[order].reshape(-1, 3 * k, a.shape[-1])
        hh = np.eye(3 * k)[None] - np.einsum("gip,pq,gjq->gij", ag, m_inv, ag)
        out[order] = np.linalg.solve(hh, e[order].reshape(-1, 3 * k, 1)).reshape(-1, 3)
        return out
    for g in np.unique(groups):
        rows = np.flatnonzero(groups == g)
        blk = a[rows].reshape(-1, a.shape[-1])
        out[rows] = np.linalg.solve(np.eye(len(blk)) - blk @ m_inv @ blk.T, e[rows].reshape(-1)).reshape(-1, 3)
    return out


def press_residuals(
    reid: Reidentification,
    features: JointFeatures,
    alpha_cmd: npt.NDArray[np.float64],
    measured: npt.NDArray[np.float64],
    noise: npt.NDArray[np.float64],
    groups: npt.NDArray[np.int64],
    direction: npt.NDArray[np.float64] | None = None,
) -> npt.NDArray[np.float64]:
    """Leave-one-target-out residuals (m, 3) [mm, mm, rad] of a converged linear candidate, from the
    hat matrix of its final (Huber-weighted) Gauss-Newton system (see ``selection``'s module doc); direction:
    (m, n) as its fit had it."""
    model = reid.geometry
    pred = measured - reid.residuals
    w = 1.0 / np.asarray(noise, dtype=np.float64)
    sw = np.sqrt(reid.pose_weights)[:, None]
    phi = features(alpha_cmd + model.dalpha[None, :], direction)
    a = pose_jacobian(model, pred, phi) * (w[None, :] * sw)[:, :, None]
    m_inv = reid.covariance / reid.scale**2  # (A^T Ω A + P)^-1
    out = loo_residuals(a, m_inv, reid.residuals * w[None, :] * sw, groups)
    return unweigh(out, w[None, :] * sw)


def unweigh(weighted: npt.NDArray[np.float64], w: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Residuals in noise units back to mm, mm, rad: ``weighted / w``, 0 where the weight is 0 (a DOF the
    instrument does not read has no residual)."""
    w = np.broadcast_to(w, weighted.shape)
    return np.divide(weighted, w, out=np.zeros_like(weighted), where=w > 0)


def idw_loo_residuals(
    comp: IDWCompensator,
    alpha_cmd: npt.NDArray[np.float64],
    measured: npt.NDArray[np.float64],
    groups: npt.NDArray[np.int64],
) -> npt.NDArray[np.float64]:
    """Left-out residuals (m, 3) [mm, mm, rad] of a geometric + IDW compensator: each target's
    measured pose against its geometry's prediction plus the IDW of the *other* targets' residuals."""
    g = comp.geometry
    pred = forward(g, alpha_cmd, initial=measured)
    res = measured - pred
    arc = g.orientation_arc_mm_per_rad
    if int(groups.max()) == int(groups.min()):  # one target only: nothing else to interpolate from
        return res
    if len(res) > IDW_DENSE_MAX_POINTS:  # every target at once, its own rows hidden (a k-d tree)
        return res - idw(pred, res, pred, arc, comp.power, point_groups=groups, query_groups=groups)
    out = np.empty_like(res)
    for k in np.unique(groups):  # a campaign of the paper's size: the same sums as ever, target by target
        rows = groups == k
        out[rows] = res[rows] - idw(pred[~rows], res[~rows], pred[rows], arc, comp.power)
    return out
