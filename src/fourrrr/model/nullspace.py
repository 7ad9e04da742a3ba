"""The redundant directions of an n-RRR: the null space of Jᵀ (internal force, preload).

A 4RRR has one such direction; a 3RRR none (its servos fix the pose, no preload); n chains n - 3."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from fourrrr.model.geometry import Geometry
from fourrrr.model.kinematics import chain_state, servo_jacobian

__all__ = ["internal_force_basis", "internal_force_bases", "internal_force_direction"]


def _servo_rows(geometry: Geometry, pose: npt.ArrayLike) -> list[tuple[float, float, float]]:
    x, y, phi = (float(v) for v in np.asarray(pose, dtype=np.float64))
    rows = []
    for ox, oy, l1, l2, l3, beta, md in geometry.chain_constants():
        gamma = beta + phi
        cx, cy = x + l3 * math.cos(gamma), y + l3 * math.sin(gamma)
        dx, dy = cx - ox, cy - oy
        dist = math.hypot(dx, dy)
        cos_arg = max(-1.0, min(1.0, (l1 * l1 + dist * dist - l2 * l2) / (2 * l1 * dist)))
        alpha = math.atan2(dy, dx) + md * math.acos(cos_arg)
        theta = math.atan2(cy - oy - l1 * math.sin(alpha), cx - ox - l1 * math.cos(alpha))
        s = l1 * math.sin(theta - alpha)
        rows.append((math.cos(theta) / s, math.sin(theta) / s, l3 * math.sin(theta - gamma) / s))
    return rows


def internal_force_basis(geometry: Geometry, pose: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Orthonormal basis of the null space of Jᵀ at ``pose`` (3,) [mm, mm, rad], shape (n, n - 3).

    For n = 4 its one column is :func:`internal_force_direction`; for a 3RRR it has no column.
    """
    if geometry.n_chains == 4:
        return internal_force_direction(geometry, pose)[:, None]
    jac = np.array(_servo_rows(geometry, pose))
    u, _, _ = np.linalg.svd(jac, full_matrices=True)
    basis = u[:, 3:]
    return basis * np.where(basis[0:1] < 0, -1.0, 1.0)


def internal_force_direction(geometry: Geometry, pose: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Unit vector n (4,) spanning the null space of Jᵀ of a 4RRR, J = ``kinematics.servo_jacobian``
    at ``pose`` (3,) [mm, mm, rad]. Other chain counts: :func:`internal_force_basis`.

    Jᵀ maps servo torques to the generalized force on the platform (virtual work,
    τ·δα = F·δX), so torques along n push on nothing: they are the internal force
    (preload) of the redundant robot. The same n spans the null space of the pose map
    δX = (JᵀJ)⁻¹Jᵀ δα: a joint correction along n changes the preload, not the pose (to first
    order). Sign: n[0] > 0. Computed as the generalized cross product (signed 3×3 minors) of
    the three columns of J, in plain floats (~15 µs: the env calls it every step, where the
    vectorised ``kinematics`` functions cost more in array overhead than in arithmetic).
    """
    if geometry.n_chains != 4:
        raise ValueError(
            f"internal_force_direction is the one redundant direction of a 4RRR; this robot has "
            f"{geometry.n_chains} chains (use internal_force_basis)"
        )
    rows = _servo_rows(geometry, pose)

    def det3(a: tuple, b: tuple, c: tuple) -> float:
        return (
            a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0]) + a[2] * (b[0] * c[1] - b[1] * c[0])
        )

    r0, r1, r2, r3 = rows
    v = np.array([det3(r1, r2, r3), -det3(r0, r2, r3), det3(r0, r1, r3), -det3(r0, r1, r2)])
    v /= np.linalg.norm(v)
    return v if v[0] > 0 else -v


def internal_force_bases(geometry: Geometry, poses: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """:func:`internal_force_basis` at many poses (k, 3) [mm, mm, rad] at once, shape (k, n, n - 3):
    the same bases (the same signs) to rounding, in array operations (the vector env's preload)."""
    p = np.atleast_2d(np.asarray(poses, dtype=np.float64))
    jac = servo_jacobian(geometry, chain_state(geometry, p))  # (k, n, 3)
    n = geometry.n_chains
    if n == 3:
        return np.zeros((p.shape[0], 3, 0))
    if n == 4:  # the generalized cross product of J's columns: the signed 3x3 minors
        r = [jac[:, c] for c in range(4)]  # the rows, each (k, 3)

        def det3(a: npt.NDArray[np.float64], b: npt.NDArray[np.float64], c: npt.NDArray[np.float64]):
            return np.einsum("ki,ki->k", a, np.cross(b, c))

        v = np.stack(
            [det3(r[1], r[2], r[3]), -det3(r[0], r[2], r[3]), det3(r[0], r[1], r[3]), -det3(r[0], r[1], r[2])], 1
        )
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        return (v * np.where(v[:, :1] > 0, 1.0, -1.0))[:, :, None]
    u, _, _ = np.linalg.svd(jac, full_matrices=True)
    basis = u[:, :, 3:]
    return basis * np.where(basis[:, 0:1, :] < 0, -1.0, 1.0)
