"""Capacity chosen from the data: cross-validation over the structured model's candidates.

The candidates: the geometric calibration + IDW (the project's default, the fallback of every
learned model), the re-identified geometry with a linear Fourier joint error of ``h`` harmonics
for each ``h`` of :data:`HARMONIC_CANDIDATES`, and the best of those with the residual MLP on top.

Scores are *leave-one-target-out* (a target measured several times is left out with all its
repeats, so a repeat never scores its twin):

- a linear candidate's by the exact identity of a regularised least-squares fit, from the fit on
  every pose: the left-out residual of target g is ``(I - H_gg)^-1 r_g``, H the hat matrix of the
  converged (linearised, Huber-weighted) Gauss-Newton. k-fold refits would score each candidate
  with a fifth fewer poses, which at 48 poses leaves the large bases underdetermined and picks a
  basis too small for the full data (measured on the varied-phi plan: 6 harmonics chosen, 8.0 µm
  of bias on P1..P8, where 12 give 2.8);
- the baseline's with its geometry fitted on every pose and the IDW of each target's residual
  from the *other* targets' residuals (a little optimistic for the baseline, never against it);
- the MLP, which has no such identity, by paired k-fold refits against its linear model: it is
  chosen only when it beats it on the same folds by more than one standard error of the
  difference.

Each pose's term is its squared residual in noise units up to ``CV_CAP`` robust scales and
linear beyond (Huber's loss: a servo slip in a left-out pose says little about a candidate).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from fourrrr.calibration import Reidentification, reidentify
from fourrrr.calibration.reidentify import joint_error_prediction, pose_jacobian, pose_rms, robust_scale
from fourrrr.compensation.idw import idw
from fourrrr.compensation.residual_mlp.features import FourierFeatures, dalpha_transfer
from fourrrr.model import forward
from fourrrr.model.geometry import Geometry

HARMONIC_CANDIDATES = (2, 4, 6, 8, 12, 16)  # Fourier harmonics per chain tried by cross-validation [-]
MLP_WEIGHT_DECAY = 1.0  # the MLP candidate's weight decay (noise units); 0.1 interpolated the noise at 48 poses
CV_FOLDS = 5  # folds of the MLP's paired cross-validation [-]
CV_ENSEMBLE = 2  # ensemble members of the MLP inside the cross-validation [-]
CV_CAP = 4.0  # a left-out pose's loss turns from quadratic to linear at CV_CAP robust scales [-]
BASELINE = "geometric+idw"
MLP = "mlp"
LOO = "leave-one-target-out"


def linear_name(h: int) -> str:
    return f"linear-h{h}"


@dataclass(frozen=True)
class Candidate:
    """One model of the cross-validation: ``harmonics`` 0 is the baseline; ``mlp`` adds the MLP."""

    name: str
    harmonics: int = 0
    mlp: bool = False


@dataclass
class Selection:
    """The cross-validation's outcome: the chosen candidate and every candidate's score.

    scores: name -> {"score": mean capped squared residual [noise units²], "se": its standard error,
    "rms_xy_um": left-out RMS position residual [µm], "rms_mm_mm_rad": (3,) RMS per DOF, "method"}.
    """

    chosen: Candidate
    candidates: list[Candidate]
    scores: dict[str, dict] = field(default_factory=dict)
    folds: int = CV_FOLDS
    rule: str = ""

    def to_dict(self) -> dict:
        return {
            "chosen": self.chosen.name,
            "harmonics": self.chosen.harmonics,
            "mlp": self.chosen.mlp,
            "folds": self.folds,
            "rule": self.rule,
            "curve": [{"candidate": c.name, **self.scores[c.name]} for c in self.candidates if c.name in self.scores],
        }


def capped_loss(
    resid: npt.NDArray[np.float64], weights: npt.NDArray[np.float64], scale: float
) -> npt.NDArray[np.float64]:
    """Per-pose score terms: residuals (m, 3) [mm, mm, rad] in noise units (weights (3,) 1/σ), the
    RMS over the DOF u, scored u² up to c = CV_CAP scales and 2 c u - c² beyond (Huber's loss,
    doubled): shape (m,). Linear, not capped, beyond c: a slip counts no more than its size, and a
    candidate that cannot predict a pose at all is not excused by a cap."""
    u = pose_rms(resid * weights[None, :])
    c = CV_CAP * scale
    return np.where(u <= c, u**2, 2.0 * c * u - c**2)


def summary(resid: npt.NDArray[np.float64], loss: npt.NDArray[np.float64], method: str) -> dict:
    return {
        "score": float(np.mean(loss)),
        "se": float(np.std(loss, ddof=1) / np.sqrt(len(loss))) if len(loss) > 1 else 0.0,
        "rms_xy_um": float(np.sqrt(np.mean(resid[:, 0] ** 2 + resid[:, 1] ** 2)) * 1e3),
        "rms_mm_mm_rad": [float(v) for v in np.sqrt(np.mean(resid**2, axis=0))],
        "method": method,
    }


def target_groups(targets: npt.NDArray[np.float64]) -> npt.NDArray[np.int64]:
    """Group index (m,) of each row's target (m, 3): repeats of a target share one."""
    _, group = np.unique(np.asarray(targets), axis=0, return_inverse=True)
    return np.asarray(group, dtype=np.int64).reshape(-1)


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


def fit_linear(
    start: Geometry,
    alpha_cmd: npt.NDArray[np.float64],
    measured: npt.NDArray[np.float64],
    harmonics: int,
    noise: npt.NDArray[np.float64],
    span_alpha: npt.NDArray[np.float64] | None = None,
) -> tuple[Reidentification, FourierFeatures]:
    """The linear candidate of ``harmonics``: re-identification from ``start`` (m poses). The
    basis spans ``span_alpha`` (k, n) [rad] (default: alpha_cmd): in k-fold refits every pose's
    command, so a held-out edge pose is not outside its fold's basis (the commands are the plan,
    known before anything is measured)."""
    span = alpha_cmd if span_alpha is None else span_alpha
    feats = FourierFeatures.from_angles(span + start.dalpha[None, :], harmonics)
    return reidentify(start, alpha_cmd, measured, feats, noise=noise), feats


def linear_prediction(
    reid: Reidentification, features: FourierFeatures, alpha_cmd: npt.NDArray[np.float64], initial
) -> npt.NDArray[np.float64]:
    """Where the re-identified model says commands (m, n) [rad] land: (m, 3) [mm, mm, rad]."""
    return joint_error_prediction(reid.geometry, reid.coef, features, alpha_cmd, initial)[1]


def press_residuals(
    reid: Reidentification,
    features: FourierFeatures,
    alpha_cmd: npt.NDArray[np.float64],
    measured: npt.NDArray[np.float64],
    noise: npt.NDArray[np.float64],
    groups: npt.NDArray[np.int64],
) -> npt.NDArray[np.float64]:
    """Leave-one-target-out residuals (m, 3) [mm, mm, rad] of a converged linear candidate, from the
    hat matrix of its final (Huber-weighted) Gauss-Newton system (see the module doc)."""
    model = reid.geometry
    pred = measured - reid.residuals
    w = 1.0 / np.asarray(noise, dtype=np.float64)
    sw = np.sqrt(reid.pose_weights)[:, None]
    a = pose_jacobian(model, pred, features(alpha_cmd + model.dalpha[None, :])) * (w[None, :] * sw)[:, :, None]
    m_inv = reid.covariance / reid.scale**2  # (A^T Ω A + P)^-1
    r = reid.residuals * w[None, :] * sw
    out = np.empty_like(r)
    for g in np.unique(groups):
        rows = np.flatnonzero(groups == g)
        ag = a[rows].reshape(-1, a.shape[-1])
        h = ag @ m_inv @ ag.T
        out[rows] = np.linalg.solve(np.eye(len(h)) - h, r[rows].reshape(-1)).reshape(-1, 3)
    return out / (w[None, :] * sw)


def idw_loo_residuals(
    comp, alpha_cmd: npt.NDArray[np.float64], measured: npt.NDArray[np.float64], groups: npt.NDArray[np.int64]
) -> npt.NDArray[np.float64]:
    """Left-out residuals (m, 3) [mm, mm, rad] of a geometric + IDW compensator: each target's
    measured pose against its geometry's prediction plus the IDW of the *other* targets' residuals."""
    g = comp.geometry
    pred = forward(g, alpha_cmd, initial=measured)
    res = measured - pred
    out = np.empty_like(res)
    arc = g.orientation_arc_mm_per_rad
    for k in np.unique(groups):
        rows = groups == k
        if rows.all():  # one target only: nothing else to interpolate from
            out[rows] = res[rows]
            continue
        out[rows] = res[rows] - idw(pred[~rows], res[~rows], pred[rows], arc, comp.power)
    return out


def scale_of(residuals: npt.NDArray[np.float64], noise: npt.NDArray[np.float64]) -> float:
    """Robust scale (noise units) of pose residuals (m, 3) [mm, mm, rad]: the cap's unit."""
    return robust_scale(residuals / np.asarray(noise)[None, :])


def mlp_inputs(
    reid: Reidentification, feats: FourierFeatures, alpha_cmd: npt.NDArray[np.float64], measured
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """The MLP's training inputs on top of a linear candidate: features at the commanded angle plus
    dalpha (what the re-identification uses), the joint-offset columns at the model's pose, and
    that pose (m, 3) [mm, mm, rad] (the residual target is measured minus it)."""
    model = reid.geometry
    pred = forward(model, alpha_cmd, initial=measured)
    return feats(alpha_cmd + model.dalpha[None, :]), dalpha_transfer(model, pred), pred


__all__ = [
    "BASELINE",
    "CV_FOLDS",
    "Candidate",
    "HARMONIC_CANDIDATES",
    "LOO",
    "MLP",
    "Selection",
    "capped_loss",
    "fit_linear",
    "fold_count",
    "idw_loo_residuals",
    "linear_name",
    "linear_prediction",
    "mlp_inputs",
    "press_residuals",
    "scale_of",
    "summary",
    "target_folds",
    "target_groups",
]
