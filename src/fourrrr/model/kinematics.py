"""Inverse kinematics of the 4RRR (SPEC §1), the chain state and the chain Jacobians.

``inverse`` is closed form. The 4RRR is redundant (4 servos, 3 DOF), so with geometric
errors no pose satisfies all four chains exactly; ``fourrrr.model.forward`` returns the pose
where the robot actually settles, in one of two compliance models:

- ``"servo"`` (default, SPEC §5): rigid links, each servo a rotary spring of stiffness k_n;
  the pose minimises ``sum_n k_n (alpha_n(pose) - alpha_true_n)^2``. Its linearisation is
  the stiffness-weighted transfer matrix Je_W.
- ``"link"``: rigid servos, follower links equally compliant along their axis; the pose
  minimises ``sum_n (|C_n - B_n| - L2_n)^2``. Its linearisation is the paper's Je.

Angles are unwrapped to lie within pi of the chain's home angle, so they are continuous
over the workspace: at home, mode +1, alpha ≈ (-81.73°, 8.27°, 98.27°, 188.27°).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from fourrrr.errors import InputError, WorkspaceError
from fourrrr.model.geometry import Geometry


def as_batch(x: npt.ArrayLike, width: int, name: str, finite: bool = True) -> tuple[npt.NDArray[np.float64], bool]:
    """``x`` as a float (n, width) array and whether it was a single row; a clear error
    naming ``name``, the row and the column for a wrong shape or (with ``finite``) a NaN/inf."""
    a = np.asarray(x, dtype=np.float64)
    single = a.ndim == 1
    a = np.atleast_2d(a)
    if a.ndim != 2 or a.shape[1] != width:
        raise InputError(f"{name}: expected shape ({width},) or (n, {width}), got {np.shape(x)}")
    if not finite:
        return a, single
    bad = ~np.isfinite(a)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        column = _COLUMN_NAMES.get(width, ())[j] if width in _COLUMN_NAMES else f"column {j + 1}"
        where = "" if single else f" row {i + 1},"
        raise InputError(f"{name}:{where} {column} is {a[i, j]}, must be finite")
    return a, single


#: How a value of an (n, width) array is named in an error, by width (poses, commands, points).
_COLUMN_NAMES: dict[int, tuple[str, ...]] = {
    3: ("x [mm]", "y [mm]", "phi [rad]"),
    4: tuple(f"alpha{n} [rad]" for n in range(1, 5)),
    2: ("x [mm]", "y [mm]"),
}


def wrap_angle(a: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Angles [rad] wrapped to [-pi, pi)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


def _home_reference(mode: int) -> npt.NDArray[np.float64]:
    """Link angles of the nominal robot at home, used to unwrap angles continuously."""
    g = Geometry.nominal()
    d = g.platform_joints(np.zeros(3))[0] - g.base
    dist = np.linalg.norm(d, axis=1)
    c = (g.L1**2 + dist**2 - g.L2**2) / (2 * g.L1 * dist)
    return np.arctan2(d[:, 1], d[:, 0]) + mode * np.arccos(c)


#: The nominal robot's link angles at home by mode, shape (4,) each [rad] (the unwrapping reference).
HOME_ALPHA_RAD = {1: _home_reference(1), -1: _home_reference(-1)}


@dataclass(frozen=True)
class ChainState:
    """Per-chain angles at a set of poses, each shape (n, 4) [rad].

    alpha: driving-link angle (true, physical); theta: follower-link angle;
    gamma: platform-joint angle ``beta_n + phi``; cos_arg: the law-of-cosines argument
    (|cos_arg| > 1 means out of reach).
    """

    alpha: npt.NDArray[np.float64]
    theta: npt.NDArray[np.float64]
    gamma: npt.NDArray[np.float64]
    cos_arg: npt.NDArray[np.float64]


def chain_state(geometry: Geometry, poses: npt.NDArray[np.float64], mode: int = 1) -> ChainState:
    """True link angles of every chain at poses of shape (n, 3) [mm, mm, rad].

    No reachability check: ``cos_arg`` is clipped for the angles and returned raw.
    """
    g = geometry
    c = g.platform_joints(poses)  # (n, 4, 2)
    d = c - g.base[None]
    dist = np.hypot(d[..., 0], d[..., 1])
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):  # a pose far out of reach gives
        cos_arg = (g.L1**2 + dist**2 - g.L2**2) / (2 * g.L1 * dist)  # inf/nan: refused by check_reach
    ref = HOME_ALPHA_RAD[mode]
    alpha = np.arctan2(d[..., 1], d[..., 0]) + mode * np.arccos(np.clip(cos_arg, -1.0, 1.0))
    alpha = ref + wrap_angle(alpha - ref)
    bx = g.base[None, :, 0] + g.L1 * np.cos(alpha)
    by = g.base[None, :, 1] + g.L1 * np.sin(alpha)
    theta = np.arctan2(c[..., 1] - by, c[..., 0] - bx)
    gamma = g.beta[None, :] + poses[:, 2:3]
    return ChainState(alpha=alpha, theta=theta, gamma=gamma, cos_arg=cos_arg)


def check_reach(cos_arg: npt.NDArray[np.float64], what: str, rows: npt.NDArray[np.float64]) -> None:
    out = ~(np.abs(cos_arg) <= 1.0)
    if out.any():
        i, n = np.argwhere(out)[0]
        raise WorkspaceError(
            f"{what} row {i + 1} ({', '.join(f'{v:.6g}' for v in rows[i])}) is out of reach of chain {n + 1} "
            f"(law-of-cosines argument {cos_arg[i, n]:.6f}, |.| must be <= 1)",
            chain=int(n) + 1,
            index=int(i),
        )


def inverse(geometry: Geometry, poses: npt.ArrayLike, mode: int = 1) -> npt.NDArray[np.float64]:
    """Commanded (encoder) joint angles that put the rigid-link robot at ``poses``.

    poses: shape (3,) or (n, 3) [mm, mm, rad]. mode: working mode, +1 (SPEC default) or -1.
    Returns alpha_cmd, shape (4,) or (n, 4) [rad]: the true link angle minus the zero offset
    dalpha_n. Raises :class:`WorkspaceError` naming the chain for an unreachable pose.
    """
    if mode not in (1, -1):
        raise InputError(f"mode must be +1 or -1, got {mode!r}")
    p, single = as_batch(poses, 3, "poses")
    state = chain_state(geometry, p, mode)
    check_reach(state.cos_arg, "pose", p)
    alpha_cmd = state.alpha - geometry.dalpha[None, :]
    return alpha_cmd[0] if single else alpha_cmd


def servo_jacobian(geometry: Geometry, state: ChainState) -> npt.NDArray[np.float64]:
    """d alpha_n / d pose at the chain state, shape (n, 4, 3) [rad/mm, rad/mm, rad/rad].

    From the loop closure projected on e(theta_n): J1_n dX = L1_n sin(theta_n - alpha_n) dalpha_n.
    """
    j1 = link_jacobian(geometry, state)
    return j1 / (geometry.L1[None, :, None] * np.sin(state.theta - state.alpha)[..., None])


def link_jacobian(geometry: Geometry, state: ChainState) -> npt.NDArray[np.float64]:
    """J1 of SPEC §3: rows [cos θ_n, sin θ_n, L3_n sin(θ_n - γ_n)], shape (n, 4, 3)."""
    th, ga = state.theta, state.gamma
    return np.stack([np.cos(th), np.sin(th), geometry.L3[None, :] * np.sin(th - ga)], axis=-1)
