"""Repeated measurements of one target: the groups, and the repeatability they show.

A campaign may measure a target pose several times (``np.repeat(plan, k, axis=0)``, a lab's
repeated moves). The rows of one target (exact equality of the target triple) form a **repeat
group**; they are repeats of one move when their commands are the same, as ``run_campaign`` and a
controller that commands the nominal inverse kinematics write them. The spread of the measured pose
within a group is the robot's repeatability plus the tracker's noise: no geometric or transmission
error, which are the same at every repeat of a move, enters it.

Two pooled estimates of the within-group standard deviation per DOF (x [mm], y [mm], phi [rad]):

- ``sigma_*``: the pooled sample standard deviation, ``sqrt(sum_i sum_j (e_ij - mean_i)^2 / dof)``
  with ``dof = sum_i (k_i - 1)`` (each group's mean costs one degree of freedom). Its square is an
  unbiased estimate of the variance, servo slips included: the RMS scatter of a repeated move.
- ``robust_sigma_*``: ``MAD_TO_SIGMA * median_ij |d_ij| / sqrt(1 + v(k_i - 1))``, where ``d_ij`` is
  row j's deviation from the median of the *other* rows of its group and ``v(m)`` the variance of the
  median of m standard normal values (so ``d_ij / sqrt(1 + v)`` has the spread of one row). It is
  the σ of the Gaussian core, which occasional servo slips (the heavy tail of SPEC §5) do not move
  while they touch fewer than about a third of the rows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

MAD_TO_SIGMA = 1.4826  # 1 / Φ⁻¹(3/4): a Gaussian's median absolute value times this is its σ [-]
# Variance of the median of m independent standard normal values, m = 1 .. 12 (Monte Carlo, 4·10^6
# samples each, ±0.1 %); beyond, the asymptotic π / (2 m), at most 8 % above the true value there.
_MEDIAN_VARIANCE = (1.0, 0.5, 0.4482, 0.2981, 0.2871, 0.2148, 0.2107, 0.1683, 0.1659, 0.1382, 0.1371, 0.1177)


def median_variance(m: int) -> float:
    """Variance of the median of ``m`` >= 1 independent standard normal values [-]."""
    if m < 1:
        raise ValueError(f"median_variance: m must be >= 1, got {m}")
    return _MEDIAN_VARIANCE[m - 1] if m <= len(_MEDIAN_VARIANCE) else math.pi / (2 * m)


def repeat_groups(targets: npt.ArrayLike) -> IntArray:
    """Group index of every row of targets (m, 3) [mm, mm, rad] (or of any keys (m, k)): rows of exactly
    equal targets share one (-0.0 equals 0.0); groups are numbered 0, 1, ... in the order of their
    first row. Shape (m,)."""
    a = np.asarray(targets, dtype=np.float64)
    t = (a.reshape(a.shape[0], -1) if a.ndim >= 2 else a.reshape(-1, 3)) + 0.0  # + 0.0: -0.0 -> 0.0
    if t.shape[0] == 0:
        return np.zeros(0, dtype=np.intp)
    _, first, inverse = np.unique(t, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")  # unique's groups, renumbered by first appearance
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return np.asarray(rank[inverse.reshape(-1)], dtype=np.intp)


def loo_median_deviation(values: npt.ArrayLike, groups: npt.ArrayLike, min_size: int = 2) -> FloatArray:
    """Each row's deviation from the median of the *other* rows of its group, divided by
    ``sqrt(1 + median_variance(k - 1))`` so that, for Gaussian scatter of σ, it has σ whatever the
    group's size k. values: (m, d); groups: (m,) as :func:`repeat_groups`. Rows of groups smaller
    than ``min_size`` (>= 2) get NaN. Returns (m, d), the unit of ``values``."""
    v = np.asarray(values, dtype=np.float64)
    v2 = v.reshape(v.shape[0], -1)
    g = np.asarray(groups, dtype=np.intp)
    out = np.full(v2.shape, np.nan)
    order = np.argsort(g, kind="stable")
    bounds = np.flatnonzero(np.diff(g[order])) + 1
    for rows in np.split(order, bounds):
        k = rows.size
        if k < max(min_size, 2):
            continue
        block = v2[rows]
        others = np.stack([np.delete(block, j, axis=0) for j in range(k)])  # (k, k - 1, d)
        out[rows] = (block - np.median(others, axis=1)) / math.sqrt(1.0 + median_variance(k - 1))
    return out.reshape(v.shape)


@dataclass(frozen=True)
class Repeatability:
    """The repeatability a campaign's repeated targets show (see the module doc for the estimators).

    n_groups_repeated: targets measured at least twice; n_rows_repeated: their rows; dof:
    sum of (k_i - 1) over them; repeats_min, repeats_max: the fewest and most rows of one of them.
    sigma_x_mm, sigma_y_mm [mm], sigma_phi_rad [rad]: pooled within-group standard deviation of the
    measured pose (ddof 1 per group). robust_sigma_x_mm, robust_sigma_y_mm [mm],
    robust_sigma_phi_rad [rad]: the same from the median absolute leave-one-out deviation, the σ of
    the Gaussian core that servo slips do not move.
    """

    n_groups_repeated: int
    n_rows_repeated: int
    dof: int
    repeats_min: int
    repeats_max: int
    sigma_x_mm: float
    sigma_y_mm: float
    sigma_phi_rad: float
    robust_sigma_x_mm: float
    robust_sigma_y_mm: float
    robust_sigma_phi_rad: float

    @property
    def sigma(self) -> FloatArray:
        """(sigma_x_mm, sigma_y_mm, sigma_phi_rad), shape (3,) [mm, mm, rad]."""
        return np.array([self.sigma_x_mm, self.sigma_y_mm, self.sigma_phi_rad])

    @property
    def sigma_mm_mm_rad(self) -> FloatArray:
        """:attr:`sigma` under the name that gives its units: shape (3,) [mm, mm, rad]."""
        return self.sigma

    @property
    def robust_sigma(self) -> FloatArray:
        """(robust_sigma_x_mm, robust_sigma_y_mm, robust_sigma_phi_rad), shape (3,) [mm, mm, rad]."""
        return np.array([self.robust_sigma_x_mm, self.robust_sigma_y_mm, self.robust_sigma_phi_rad])

    def text(self) -> str:
        """One phrase, e.g. ``repeated: 12 targets x 5, repeatability sx 4.1 µm, sy 3.9 µm, sphi
        0.0021 deg (robust 1.2 µm, 1.1 µm, 0.0009 deg)``."""
        k = str(self.repeats_min) if self.repeats_min == self.repeats_max else f"{self.repeats_min}-{self.repeats_max}"
        return (
            f"repeated: {self.n_groups_repeated} target{'s' if self.n_groups_repeated != 1 else ''} x {k}, "
            f"repeatability sx {self.sigma_x_mm * 1e3:.2g} µm, sy {self.sigma_y_mm * 1e3:.2g} µm, "
            f"sphi {math.degrees(self.sigma_phi_rad):.2g} deg (robust {self.robust_sigma_x_mm * 1e3:.2g} µm, "
            f"{self.robust_sigma_y_mm * 1e3:.2g} µm, {math.degrees(self.robust_sigma_phi_rad):.2g} deg)"
        )


def repeatability(errors: npt.ArrayLike, groups: npt.ArrayLike) -> Repeatability | None:
    """The repeatability of measured pose errors (m, 3) (measured minus target, δφ wrapped) [mm, mm,
    rad] in repeat groups (m,) (:func:`repeat_groups`); None when no target is measured twice."""
    e = np.asarray(errors, dtype=np.float64).reshape(-1, 3)
    g = np.asarray(groups, dtype=np.intp)
    counts = np.bincount(g) if g.size else np.zeros(0, dtype=np.intp)
    rep = counts[g] >= 2 if g.size else np.zeros(0, dtype=bool)
    if not rep.any():
        return None
    sizes = counts[counts >= 2]
    dof = int(np.sum(sizes - 1))
    means = np.zeros((counts.size, 3))
    np.add.at(means, g, e)
    means /= np.maximum(counts, 1)[:, None]
    sigma = np.sqrt(np.sum((e[rep] - means[g[rep]]) ** 2, axis=0) / dof)
    robust = MAD_TO_SIGMA * np.median(np.abs(loo_median_deviation(e, g)[rep]), axis=0)
    return Repeatability(
        n_groups_repeated=int(sizes.size),
        n_rows_repeated=int(rep.sum()),
        dof=dof,
        repeats_min=int(sizes.min()),
        repeats_max=int(sizes.max()),
        sigma_x_mm=float(sigma[0]),
        sigma_y_mm=float(sigma[1]),
        sigma_phi_rad=float(sigma[2]),
        robust_sigma_x_mm=float(robust[0]),
        robust_sigma_y_mm=float(robust[1]),
        robust_sigma_phi_rad=float(robust[2]),
    )


def repeat_outliers(
    errors: npt.ArrayLike, groups: npt.ArrayLike, scale: npt.ArrayLike, bound: float, min_size: int = 3
) -> tuple[FloatArray, FloatArray, npt.NDArray[np.bool_]]:
    """The rows that disagree with their own repeats: a servo slip, a tracker glitch, a typo.

    errors: (m, 3) measured minus target [mm, mm, rad]; groups: (m,) (:func:`repeat_groups`); scale:
    (3,) the repeatability a row is judged by [mm, mm, rad]; bound: the largest standardised deviation
    a good row may have [-]. In each group of at least ``min_size`` rows (>= 3: of two rows that
    disagree neither can be named), one at a time, the row of largest score (largest |deviation from
    the median of the other rows| / ``scale`` over the DOF, :func:`loo_median_deviation`) beyond
    ``bound`` is flagged and the group judged again without it, while ``min_size`` rows remain: so one
    wrong row does not pull the median its repeats are judged by (in a group of 3, the median of the
    other two is their mean). Returns each row's deviation (m, 3) and score (m,) as last judged (NaN
    for rows of smaller groups), and the flagged rows (m,) bool.
    """
    e = np.asarray(errors, dtype=np.float64).reshape(-1, 3)
    g = np.asarray(groups, dtype=np.intp)
    s = np.asarray(scale, dtype=np.float64)
    dev = np.full(e.shape, np.nan)
    score = np.full(e.shape[0], np.nan)
    flagged = np.zeros(e.shape[0], dtype=bool)
    min_size = max(min_size, 3)
    order = np.argsort(g, kind="stable")
    for rows in np.split(order, np.flatnonzero(np.diff(g[order])) + 1):
        live = rows
        while live.size >= min_size:
            d = loo_median_deviation(e[live], np.zeros(live.size, dtype=np.intp))
            sc = np.max(np.abs(d) / s, axis=1)
            dev[live], score[live] = d, sc
            worst = int(np.argmax(sc))
            if not sc[worst] > bound:
                break
            flagged[live[worst]] = True
            live = np.delete(live, worst)
    return dev, score, flagged
