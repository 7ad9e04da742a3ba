"""What a plan's measurements can tell apart: the truncated SVD of the (weighted, column-scaled)
stacked matrix (3m, 7n) of an identification, its rank cut, and the report of it
(:class:`Identifiability`: rank, singular values, condition number, the unidentifiable parameter
combinations, each parameter's σ from the noise).

Beyond ``FULL_SVD_MAX_ROWS`` rows every SVD is the economy one: memory and time linear in the number
of poses m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from fourrrr.measure import RANK_RTOL_WEIGHTED

RANK_RTOL_EXACT = 1e-9  # unweighted solve: only exactly dependent directions (s < this × s_max) are dropped
# Without phi (a one-point instrument) a handful of directions that the orientation used to show fall to
# 1e-4 .. 1e-3 of s_max (robot 3 of the paper-no-backlash preset: 6 of them, 1.7 .. 15 of 1.19e4): kept, the ~100 µm
# the reducers leave pull them to errors of 10-20 mm and the held-out error grows 1.6x (robots 0-9, the
# paper's plan). Cut at the level where a two-point campaign's weakest kept direction sits (~1e-3): what
# positions alone see as well as that stays identified, the rest is held at nominal and reported. The
# paper's unweighted solve takes the same cut then.
RANK_RTOL_POSITION_ONLY = 1e-3


def rank_rtol(sigma: npt.ArrayLike | None, weighted: bool = True) -> float:
    """The relative rank cut of a fit whose rows have the pose σ ``sigma`` (``RANK_RTOL_POSITION_ONLY``
    when phi is not measured)."""
    if sigma is not None and not np.isfinite(np.asarray(sigma, dtype=np.float64)[2]):
        return RANK_RTOL_POSITION_ONLY
    return RANK_RTOL_WEIGHTED if weighted else RANK_RTOL_EXACT


# Up to this many stacked rows (400 poses, the largest campaign of the learning curve) the SVD is the
# full one, bit for bit as before (its u is at most 1,200² doubles, 11.5 MB); beyond, the economy one.
FULL_SVD_MAX_ROWS = 1200


@dataclass(frozen=True)
class Identifiability:
    """Identifiability of a plan: what the measurements can and cannot tell apart.

    singular_values: of the (weighted, scaled) stacked matrix, descending.
    null_space: shape (7n - rank, 7n), unit vectors in parameter units (rad, mm) of the
    combinations the plan cannot see. std: shape (7n,) standard deviation of each identified
    parameter from the measurement noise [rad, mm], on the identifiable subspace. names: the
    7n parameter names of the robot (``Geometry.param_names``).
    """

    rank: int
    singular_values: npt.NDArray[np.float64]
    condition_number: float
    null_space: npt.NDArray[np.float64]
    std: npt.NDArray[np.float64]
    names: tuple[str, ...]

    @property
    def n_params(self) -> int:
        """The robot's 7n parameters."""
        return len(self.names)

    def null_combinations(self, top: int = 3) -> list[str]:
        """Each unidentifiable direction as its largest components, e.g. ``+0.71·dbeta_1 -0.70·dXO_1``."""
        out = []
        for v in self.null_space:
            order = np.argsort(-np.abs(v))[:top]
            terms = [f"{v[i]:+.2f}·{self.names[i]}" for i in order if abs(v[i]) > 0.05]
            out.append(" ".join(terms))
        return out


@dataclass(frozen=True)
class Subspace:
    """The identifiable part of a truncated SVD ``a ≈ u s vᵀ``: u (3m, r), s (r,), v (7n, r)."""

    u: npt.NDArray[np.float64]
    s: npt.NDArray[np.float64]
    v: npt.NDArray[np.float64]


def _svd(a: npt.NDArray[np.float64]) -> tuple[npt.NDArray[np.float64], ...]:
    """SVD of a stacked matrix (m, 7n): u (m, k), s (k,), vt (7n, 7n), k = min(m, 7n) beyond
    ``FULL_SVD_MAX_ROWS`` rows, where memory and time grow linearly with m."""
    # The economy u is (m, 7n), not (m, m): the full u of 5,040 poses alone is 15,120² doubles (1.8 GB),
    # of 10^6 poses 72 TB. Up to FULL_SVD_MAX_ROWS rows the full SVD is kept: its first 28 columns of u
    # differ from the economy ones in the last bit (LAPACK builds Q in another order), and every
    # calibration the project has published was computed with it. With fewer rows than parameters it
    # is needed anyway, so that vt spans all 7n parameters (the null space is complete).
    return lapack_svd(a, full=a.shape[0] <= FULL_SVD_MAX_ROWS or a.shape[0] < a.shape[1])


def lapack_svd(a: npt.NDArray[np.float64], full: bool) -> tuple[npt.NDArray[np.float64], ...]:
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


def identifiability_of(
    a: npt.NDArray[np.float64], col_scale: npt.NDArray[np.float64], rtol: float, names: tuple[str, ...]
) -> tuple[Identifiability, npt.NDArray[np.float64], Subspace]:
    """SVD of the (weighted, column-scaled) matrix ``a`` (3m, 7n) of parameters ``names``. Returns
    the report, its pseudo-inverse (7n, 3m) and the identifiable subspace."""
    u, s, vt = _svd(a)
    keep = s > rtol * s[0]
    rank = int(keep.sum())
    s_r, v_r, u_r = s[:rank], vt[:rank].T, u[:, :rank]
    pinv = (v_r / s_r) @ u_r.T  # in scaled parameters
    null = vt[rank:] / col_scale[None, :]  # back to rad / mm
    null /= np.linalg.norm(null, axis=1, keepdims=True)
    cov_scaled = (v_r / s_r**2) @ v_r.T
    std = np.sqrt(np.diag(cov_scaled)) / col_scale
    idf = Identifiability(
        rank=rank,
        singular_values=s,
        condition_number=float(s_r[0] / s_r[-1]),
        null_space=null,
        std=std,
        names=names,
    )
    return idf, pinv, Subspace(u_r, s_r, v_r)
