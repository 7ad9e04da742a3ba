"""Inverse kinematics of a planar n-RRR (SPEC §1, §11), the chain state and the chain Jacobians.

``inverse`` is closed form. With n >= 4 chains the robot is redundant (n servos, 3 DOF), so
with geometric errors no pose satisfies every chain exactly; ``fourrrr.model.forward`` returns
the pose where the robot actually settles, in one of two compliance models:

- ``"servo"`` (default, SPEC §5): rigid links, each servo a rotary spring of stiffness k_n;
  the pose minimises ``sum_n k_n (alpha_n(pose) - alpha_true_n)^2``. Its linearisation is
  the stiffness-weighted transfer matrix Je_W.
- ``"link"``: rigid servos, follower links equally compliant along their axis; the pose
  minimises ``sum_n (|C_n - B_n| - L2_n)^2``. Its linearisation is the paper's Je.

Each chain has its working mode (the robot description's, flipped by ``mode=-1``). Angles are
unwrapped to lie within pi of the nominal robot's home angle, so they are continuous over the
workspace: the paper's 4RRR at home, mode +1, has alpha ≈ (-81.73°, 8.27°, 98.27°, 188.27°).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from fourrrr.errors import InputError, WorkspaceError
from fourrrr.model.geometry import Geometry


def as_batch(
    x: npt.ArrayLike, width: int, name: str, finite: bool = True, columns: tuple[str, ...] | None = None
) -> tuple[npt.NDArray[np.float64], bool]:
    """``x`` as a float (n, width) array and whether it was a single row; a clear error
    naming ``name``, the row and the column for a wrong shape or (with ``finite``) a NaN/inf.

    columns: the names of the columns in errors (default: poses for width 3, points for 2,
    joint angles otherwise; pass :func:`alpha_columns` for a 3RRR's commands)."""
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
        names = columns if columns is not None else _COLUMN_NAMES.get(width, alpha_columns(width))
        column = names[j] if j < len(names) else f"column {j + 1}"
        where = "" if single else f" row {i + 1},"
        raise InputError(f"{name}:{where} {column} is {a[i, j]}, must be finite")
    return a, single


#: How a value of an (n, width) array is named in an error, by width (poses, points).
_COLUMN_NAMES: dict[int, tuple[str, ...]] = {
    3: ("x [mm]", "y [mm]", "phi [rad]"),
    2: ("x [mm]", "y [mm]"),
}


def alpha_columns(n_chains: int) -> tuple[str, ...]:
    """Names of the joint-angle columns of an (m, n) command array in errors."""
    return tuple(f"alpha{c} [rad]" for c in range(1, n_chains + 1))


def wrap_angle(a: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Angles [rad] wrapped to [-pi, pi)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class ChainState:
    """Per-chain angles at m poses, each shape (m, n) [rad].

    alpha: driving-link angle (true, physical); theta: follower-link angle;
    gamma: platform-joint angle ``beta_n + phi``; cos_arg: the law-of-cosines argument
    (|cos_arg| > 1 means out of reach); dist_mm: the distance |C_n - O_n| from base to platform
    joint [mm], which must lie in the chain's reach |L1 - L2| .. L1 + L2.
    """

    alpha: npt.NDArray[np.float64]
    theta: npt.NDArray[np.float64]
    gamma: npt.NDArray[np.float64]
    cos_arg: npt.NDArray[np.float64]
    dist_mm: npt.NDArray[np.float64]


def chain_state(geometry: Geometry, poses: npt.NDArray[np.float64], mode: int = 1) -> ChainState:
    """True link angles of every chain at poses of shape (n, 3) [mm, mm, rad].

    No reachability check: ``cos_arg`` is clipped for the angles and returned raw.
    """
    g = geometry
    c, d, dist, cos_arg = _reach(g, poses)
    ref = g.robot.home_alpha(mode)
    alpha = np.arctan2(d[..., 1], d[..., 0]) + (mode * g.mode) * np.arccos(np.clip(cos_arg, -1.0, 1.0))
    alpha = ref + wrap_angle(alpha - ref)
    bx = g.base[None, :, 0] + g.L1 * np.cos(alpha)
    by = g.base[None, :, 1] + g.L1 * np.sin(alpha)
    theta = np.arctan2(c[..., 1] - by, c[..., 0] - bx)
    gamma = g.beta[None, :] + poses[:, 2:3]
    return ChainState(alpha=alpha, theta=theta, gamma=gamma, cos_arg=cos_arg, dist_mm=dist)


def _reach(
    g: Geometry, poses: npt.NDArray[np.float64]
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Platform joints C (m, n, 2) [mm], C - O (m, n, 2) [mm], |C - O| (m, n) [mm] and the law-of-cosines
    argument (m, n) at poses (m, 3): what a chain's reach is judged by."""
    c = g.platform_joints(poses)
    d = c - g.base[None]
    dist = np.hypot(d[..., 0], d[..., 1])
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):  # a pose far out of reach gives
        cos_arg = (g.L1**2 + dist**2 - g.L2**2) / (2 * g.L1 * dist)  # inf/nan: refused by check_reach
    return c, d, dist, cos_arg


def in_reach(geometry: Geometry, poses: npt.NDArray[np.float64]) -> bool:
    """Whether every chain reaches every pose (m, 3) (``check_reach`` would pass), without the angles."""
    return bool(np.all(np.abs(_reach(geometry, poses)[3]) <= 1.0))


def reach_text(geometry: Geometry, state: ChainState, i: int, n: int) -> str:
    """Chain n's (0-based) reach at pose i in millimetres: where its platform joint is against what its links span."""
    lo, hi = abs(geometry.L1[n] - geometry.L2[n]), geometry.L1[n] + geometry.L2[n]
    return f"|C{n + 1} - O{n + 1}| = {state.dist_mm[i, n]:.3f} mm, its reach |L1 - L2| .. L1 + L2 = {lo:.3f} .. {hi:.3f} mm"


def check_reach(geometry: Geometry, state: ChainState, what: str, rows: npt.NDArray[np.float64]) -> None:
    out = ~(np.abs(state.cos_arg) <= 1.0)
    if out.any():
        i, n = np.argwhere(out)[0]
        raise WorkspaceError(
            f"{what} row {i + 1} ({', '.join(f'{v:.6g}' for v in rows[i])}) is out of reach of chain {n + 1} "
            f"({reach_text(geometry, state, int(i), int(n))})",
            chain=int(n) + 1,
            index=int(i),
        )


def home_command(geometry: Geometry, mode: int = 1) -> npt.NDArray[np.float64]:
    """The command (n,) [rad] that puts ``geometry``'s rigid-link robot at home, the pose (0, 0, 0):
    where a campaign's robot returns before each pose (SPEC §6), and so where a move "from home" starts."""
    return inverse(geometry, np.zeros(3), mode=mode)


def inverse(geometry: Geometry, poses: npt.ArrayLike, mode: int = 1) -> npt.NDArray[np.float64]:
    """Commanded (encoder) joint angles that put the rigid-link robot at ``poses``.

    poses: shape (3,) or (m, 3) [mm, mm, rad]. mode: +1 (the robot's working modes, SPEC §11)
    or -1 (every chain flipped). Returns alpha_cmd, shape (n,) or (m, n) [rad] for n chains:
    the true link angle minus the zero offset
    dalpha_n. Raises :class:`WorkspaceError` naming the chain for an unreachable pose.
    """
    if mode not in (1, -1):
        raise InputError(f"mode must be +1 or -1, got {mode!r}")
    p, single = as_batch(poses, 3, "poses")
    state = chain_state(geometry, p, mode)
    check_reach(geometry, state, "pose", p)
    alpha_cmd = state.alpha - geometry.dalpha[None, :]
    return alpha_cmd[0] if single else alpha_cmd


def servo_jacobian(geometry: Geometry, state: ChainState) -> npt.NDArray[np.float64]:
    """d alpha_n / d pose at the chain state, shape (m, n, 3) [rad/mm, rad/mm, rad/rad].

    From the loop closure projected on e(theta_n): J1_n dX = L1_n sin(theta_n - alpha_n) dalpha_n.
    """
    j1 = link_jacobian(geometry, state)
    return j1 / (geometry.L1[None, :, None] * np.sin(state.theta - state.alpha)[..., None])


def link_jacobian(geometry: Geometry, state: ChainState) -> npt.NDArray[np.float64]:
    """J1 of SPEC §3: rows [cos θ_n, sin θ_n, L3_n sin(θ_n - γ_n)], shape (m, n, 3)."""
    th, ga = state.theta, state.gamma
    return np.stack([np.cos(th), np.sin(th), geometry.L3[None, :] * np.sin(th - ga)], axis=-1)
