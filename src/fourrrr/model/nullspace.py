"""The redundant direction of the 4RRR: the null space of Jᵀ (internal force, preload)."""

from __future__ import annotations

import functools
import math

import numpy as np
import numpy.typing as npt

from fourrrr.model.geometry import N_CHAINS, Geometry

__all__ = ["internal_force_direction"]


@functools.lru_cache(maxsize=64)
def _chain_constants(geometry: Geometry) -> tuple[tuple[float, ...], ...]:
    """Per chain (XO, YO, L1, L2, L3, beta) as plain floats [mm, rad]."""
    return tuple(
        (
            float(geometry.base[n, 0]),
            float(geometry.base[n, 1]),
            float(geometry.L1[n]),
            float(geometry.L2[n]),
            float(geometry.L3[n]),
            float(geometry.beta[n]),
        )
        for n in range(N_CHAINS)
    )


def internal_force_direction(geometry: Geometry, pose: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Unit vector n (4,) spanning the null space of Jᵀ, J = ``kinematics.servo_jacobian`` at ``pose``
    (3,) [mm, mm, rad].

    Jᵀ maps servo torques to the generalized force on the platform (virtual work,
    τ·δα = F·δX), so torques along n push on nothing: they are the internal force
    (preload) of the redundant robot. The same n spans the null space of the pose map
    δX = (JᵀJ)⁻¹Jᵀ δα: a joint correction along n changes the preload, not the pose (to first
    order). Sign: n[0] > 0. Computed as the generalized cross product (signed 3×3 minors) of
    the three columns of J, in plain floats (~15 µs: the env calls it every step, where the
    vectorised ``kinematics`` functions cost more in array overhead than in arithmetic).
    """
    x, y, phi = (float(v) for v in np.asarray(pose, dtype=np.float64))
    rows = []
    for ox, oy, l1, l2, l3, beta in _chain_constants(geometry):
        gamma = beta + phi
        cx, cy = x + l3 * math.cos(gamma), y + l3 * math.sin(gamma)
        dx, dy = cx - ox, cy - oy
        dist = math.hypot(dx, dy)
        cos_arg = max(-1.0, min(1.0, (l1 * l1 + dist * dist - l2 * l2) / (2 * l1 * dist)))
        alpha = math.atan2(dy, dx) + math.acos(cos_arg)  # working mode +1
        theta = math.atan2(cy - oy - l1 * math.sin(alpha), cx - ox - l1 * math.cos(alpha))
        s = l1 * math.sin(theta - alpha)
        rows.append((math.cos(theta) / s, math.sin(theta) / s, l3 * math.sin(theta - gamma) / s))

    def det3(a: tuple, b: tuple, c: tuple) -> float:
        return (
            a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0]) + a[2] * (b[0] * c[1] - b[1] * c[0])
        )

    r0, r1, r2, r3 = rows
    v = np.array([det3(r1, r2, r3), -det3(r0, r2, r3), det3(r0, r1, r3), -det3(r0, r1, r2)])
    v /= np.linalg.norm(v)
    return v if v[0] > 0 else -v
