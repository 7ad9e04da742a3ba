"""Linear error model of a planar n-RRR (Eqs. 4–8, corrected in SPEC §3; n chains, SPEC §11).

Per chain n, differentiating the loop ``M = O_n + L1 e(alpha) + L2 e(theta) - L3 e(gamma)``
and projecting on e(theta_n):

    cos θ δx + sin θ δy + L3 sin(θ-γ) δφ
      = L1 sin(θ-α) δα + cos(θ-α) δL1 - L3 sin(θ-γ) δβ - cos(θ-γ) δL3
        + cos θ δXO + sin θ δYO + δL2

i.e. ``J1 δX = J2 δd``. The pose error of commanding the model's inverse kinematics on a
robot whose geometry differs by δd is ``δX = Je δd``:

- ``weighted=False``: the paper's ``Je = (J1ᵀJ1)⁻¹J1ᵀJ2`` (the linearisation of
  ``forward.forward(model="link")``);
- ``weighted=True``: ``Je_W = (J1ᵀWJ1)⁻¹J1ᵀWJ2``, ``W = diag(k_n / (L1_n sin(θ_n-α_n))²)``,
  the linearisation of the servo-compliant equilibrium ``forward.forward(model="servo")``.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from fourrrr.model.geometry import PARAMS_PER_CHAIN, Geometry
from fourrrr.model.kinematics import ChainState, as_batch, chain_state, check_reach, link_jacobian


def _state(geometry: Geometry, poses: npt.ArrayLike, mode: int) -> tuple[ChainState, npt.NDArray[np.float64], bool]:
    p, single = as_batch(poses, 3, "poses")
    state = chain_state(geometry, p, mode)
    check_reach(geometry, state, "pose", p)
    return state, p, single


def j1(geometry: Geometry, poses: npt.ArrayLike, mode: int = 1) -> npt.NDArray[np.float64]:
    """J1 at poses (3,) or (m, 3) [mm, mm, rad]: shape (n, 3) or (m, n, 3) for n chains."""
    state, _, single = _state(geometry, poses, mode)
    out = link_jacobian(geometry, state)
    return out[0] if single else out


def _j2_from_state(geometry: Geometry, state: ChainState) -> npt.NDArray[np.float64]:
    al, th, ga = state.alpha, state.theta, state.gamma
    L1, L3 = geometry.L1[None, :], geometry.L3[None, :]
    blocks = np.stack(
        [
            L1 * np.sin(th - al),  # dalpha
            np.cos(th - al),  # dL1
            -L3 * np.sin(th - ga),  # dbeta
            -np.cos(th - ga),  # dL3
            np.cos(th),  # dXO
            np.sin(th),  # dYO
            np.ones_like(th),  # dL2
        ],
        axis=-1,
    )  # (m, n, 7)
    m, nc = al.shape
    out = np.zeros((m, nc, nc * PARAMS_PER_CHAIN))
    for c in range(nc):
        out[:, c, c * PARAMS_PER_CHAIN : (c + 1) * PARAMS_PER_CHAIN] = blocks[:, c, :]
    return out


def j2(geometry: Geometry, poses: npt.ArrayLike, mode: int = 1) -> npt.NDArray[np.float64]:
    """J2 at poses (3,) or (m, 3): block diagonal, shape (n, 7n) or (m, n, 7n)."""
    state, _, single = _state(geometry, poses, mode)
    out = _j2_from_state(geometry, state)
    return out[0] if single else out


def chain_weights(
    geometry: Geometry, state: ChainState, stiffness: npt.ArrayLike | None = None
) -> npt.NDArray[np.float64]:
    """Diagonal of W = k_n / (L1_n sin(θ_n-α_n))², shape (m, n); only ratios matter.

    stiffness: k_n, shape (n,) (default: the robot description's relative stiffnesses)."""
    k = geometry.stiffness if stiffness is None else np.asarray(stiffness, dtype=np.float64)
    return k[None, :] / (geometry.L1[None, :] * np.sin(state.theta - state.alpha)) ** 2


def transfer_matrix(
    geometry: Geometry,
    poses: npt.ArrayLike,
    weighted: bool = False,
    *,
    stiffness: npt.ArrayLike | None = None,
    mode: int = 1,
) -> npt.NDArray[np.float64]:
    """Error-transfer matrix Je (or Je_W) at poses (3,) or (m, 3) [mm, mm, rad].

    Returns shape (3, 7n) or (m, 3, 7n): rows δx [mm], δy [mm], δφ [rad] per unit of each
    error parameter [rad or mm]. For n = 3 both are J1⁻¹J2 (no redundancy to weigh).
    """
    state, _, single = _state(geometry, poses, mode)
    a = link_jacobian(geometry, state)  # (m, n, 3)
    b = _j2_from_state(geometry, state)  # (m, n, 7n)
    if weighted:
        w = chain_weights(geometry, state, stiffness)
        aw = a * w[..., None]
    else:
        aw = a
    lhs = np.einsum("nki,nkj->nij", aw, a)
    rhs = np.einsum("nki,nkj->nij", aw, b)
    out = np.linalg.solve(lhs, rhs)
    return out[0] if single else out
