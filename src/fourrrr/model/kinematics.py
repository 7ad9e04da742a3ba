"""Inverse and forward kinematics of the 4RRR (SPEC §1, §5).

``inverse`` is closed form. The 4RRR is redundant (4 servos, 3 DOF), so with geometric
errors no pose satisfies all four chains exactly; ``forward`` returns the pose where the
robot actually settles. Two compliance models are offered:

- ``"servo"`` (default, SPEC §5): rigid links, each servo a rotary spring of stiffness k_n;
  the pose minimises ``sum_n k_n (alpha_n(pose) - alpha_true_n)^2``. Its linearisation is
  the stiffness-weighted transfer matrix Je_W.
- ``"link"``: rigid servos, follower links equally compliant along their axis; the pose
  minimises ``sum_n (|C_n - B_n| - L2_n)^2``. Its linearisation is the paper's Je.

Angles are unwrapped to lie within pi of the chain's home angle, so they are continuous
over the workspace: at home, mode +1, alpha ≈ (-81.73°, 8.27°, 98.27°, 188.27°).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from fourrrr.model.geometry import N_CHAINS, Geometry
from fourrrr.errors import InputError, WorkspaceError



FORWARD_TOL_MM = 1e-9  # Gauss-Newton stops when the step is below this [mm, mm*rad scale]
FORWARD_MAX_ITER = 30
FAST_PATH_ROWS = 8  # up to this many commands go through the plain-float solver first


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
_COLUMN_NAMES: dict[int, tuple[str, ...]] = {3: ("x [mm]", "y [mm]", "phi [rad]"),
                                             4: tuple(f"alpha{n} [rad]" for n in range(1, 5)),
                                             2: ("x [mm]", "y [mm]")}


def wrap_angle(a: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Angles [rad] wrapped to [-pi, pi)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


def _home_reference(mode: int) -> npt.NDArray[np.float64]:
    """Link angles of the nominal robot at home, used to unwrap angles continuously."""
    g = Geometry.nominal()
    d = g.platform_joints(np.zeros(3))[0] - g.base
    dist = np.linalg.norm(d, axis=1)
    c = (g.L1 ** 2 + dist ** 2 - g.L2 ** 2) / (2 * g.L1 * dist)
    return np.arctan2(d[:, 1], d[:, 0]) + mode * np.arccos(c)


_HOME_REF = {1: _home_reference(1), -1: _home_reference(-1)}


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
        cos_arg = (g.L1 ** 2 + dist ** 2 - g.L2 ** 2) / (2 * g.L1 * dist)  # inf/nan: refused by _check_reach
    ref = _HOME_REF[mode]
    alpha = np.arctan2(d[..., 1], d[..., 0]) + mode * np.arccos(np.clip(cos_arg, -1.0, 1.0))
    alpha = ref + wrap_angle(alpha - ref)
    bx = g.base[None, :, 0] + g.L1 * np.cos(alpha)
    by = g.base[None, :, 1] + g.L1 * np.sin(alpha)
    theta = np.arctan2(c[..., 1] - by, c[..., 0] - bx)
    gamma = g.beta[None, :] + poses[:, 2:3]
    return ChainState(alpha=alpha, theta=theta, gamma=gamma, cos_arg=cos_arg)


def _check_reach(cos_arg: npt.NDArray[np.float64], what: str, rows: npt.NDArray[np.float64]) -> None:
    out = ~(np.abs(cos_arg) <= 1.0)
    if out.any():
        i, n = np.argwhere(out)[0]
        raise WorkspaceError(
            f"{what} row {i + 1} ({', '.join(f'{v:.6g}' for v in rows[i])}) is out of reach of chain {n + 1} "
            f"(law-of-cosines argument {cos_arg[i, n]:.6f}, |.| must be <= 1)",
            chain=int(n) + 1, index=int(i),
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
    _check_reach(state.cos_arg, "pose", p)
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


def _solve_normal(jac: npt.NDArray[np.float64], r: npt.NDArray[np.float64],
                  w: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Weighted least-squares step (JᵀWJ)⁻¹JᵀWr for a batch of 4×3 systems, shape (n, 3).

    Explicit 3×3 cofactor inverse: ~5× faster than batched ``np.linalg.solve`` here.
    """
    jw = jac * w[None, :, None]
    h = [[np.sum(jw[:, :, i] * jac[:, :, j], axis=1) for j in range(3)] for i in range(3)]
    b = [np.sum(jw[:, :, i] * r, axis=1) for i in range(3)]
    c00 = h[1][1] * h[2][2] - h[1][2] * h[2][1]
    c01 = h[1][2] * h[2][0] - h[1][0] * h[2][2]
    c02 = h[1][0] * h[2][1] - h[1][1] * h[2][0]
    c11 = h[0][0] * h[2][2] - h[0][2] * h[2][0]
    c12 = h[0][1] * h[2][0] - h[0][0] * h[2][1]
    c22 = h[0][0] * h[1][1] - h[0][1] * h[1][0]
    det = h[0][0] * c00 + h[0][1] * c01 + h[0][2] * c02
    x0 = (c00 * b[0] + c01 * b[1] + c02 * b[2]) / det
    x1 = (c01 * b[0] + c11 * b[1] + c12 * b[2]) / det
    x2 = (c02 * b[0] + c12 * b[1] + c22 * b[2]) / det
    return np.stack([x0, x1, x2], axis=1)


def _home_pinv(mode: int) -> npt.NDArray[np.float64]:
    g = Geometry.nominal()
    jac = servo_jacobian(g, chain_state(g, np.zeros((1, 3)), mode))[0]
    return np.linalg.pinv(jac)


_HOME_PINV: dict[int, npt.NDArray[np.float64]] = {}


def _linear_start(g: Geometry, alpha_true: npt.NDArray[np.float64], mode: int) -> npt.NDArray[np.float64]:
    """First guess: the nominal robot's home Jacobian applied to the angle change."""
    if mode not in _HOME_PINV:
        _HOME_PINV[mode] = _home_pinv(mode)
    return wrap_angle(alpha_true - _HOME_REF[mode][None, :]) @ _HOME_PINV[mode].T


def _terms(g: Geometry, p: npt.NDArray[np.float64], alpha_true: npt.NDArray[np.float64], model: str,
           mode: int) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Residuals (n, 4), their pose Jacobian (n, 4, 3) and the law-of-cosines arguments (n, 4).

    e(θ), sin(θ-α), sin(θ-γ) come from the joint positions directly (cross products), not
    from angles: forward's inner loop needs one atan2 and one acos per chain, nothing more.
    """
    gamma = g.beta[None, :] + p[:, 2:3]
    cg, sg = np.cos(gamma), np.sin(gamma)
    cx = p[:, 0:1] + g.L3 * cg
    cy = p[:, 1:2] + g.L3 * sg
    ox, oy = g.base[:, 0], g.base[:, 1]
    dx, dy = cx - ox, cy - oy
    dist = np.hypot(dx, dy)
    cos_arg = (g.L1 ** 2 + dist ** 2 - g.L2 ** 2) / (2 * g.L1 * dist)
    if model == "servo":
        ref = _HOME_REF[mode]
        alpha = np.arctan2(dy, dx) + mode * np.arccos(np.clip(cos_arg, -1.0, 1.0))
        alpha = ref + wrap_angle(alpha - ref)
        r = wrap_angle(alpha - alpha_true)
    else:
        alpha = alpha_true
    ca, sa = np.cos(alpha), np.sin(alpha)
    ex, ey = cx - (ox + g.L1 * ca), cy - (oy + g.L1 * sa)
    length = np.hypot(ex, ey)
    ex, ey = ex / length, ey / length
    s_tg = cg * ey - sg * ex  # sin(θ - γ)
    jac = np.stack([ex, ey, g.L3 * s_tg], axis=-1)
    if model == "servo":
        with np.errstate(divide="ignore", invalid="ignore"):  # a stretched chain (sin(θ - α) = 0) is
            jac = jac / (g.L1 * (ca * ey - sa * ex))[..., None]  # singular: inf, which the caller refuses
    else:
        r = length - g.L2
    return r, jac, cos_arg


def _forward_one(g: Geometry, alpha_true: npt.NDArray[np.float64], start: npt.NDArray[np.float64],
                 w: npt.NDArray[np.float64], model: str, mode: int, tol: float) -> npt.NDArray[np.float64] | None:
    """Plain-float Gauss-Newton for one command (a single move: ~10x less overhead than numpy).

    Returns the pose, or None when it does not converge quickly (the batched solver, with
    its line search and fallback, then decides).
    """
    ref = _HOME_REF[mode]
    chains = [(float(g.base[n, 0]), float(g.base[n, 1]), float(g.L1[n]), float(g.L2[n]), float(g.L3[n]),
               float(g.beta[n]), float(alpha_true[n]), float(w[n]), float(ref[n])) for n in range(N_CHAINS)]
    x, y, phi = (float(v) for v in start)
    two_pi = 2 * math.pi
    for _ in range(12):
        h00 = h01 = h02 = h11 = h12 = h22 = b0 = b1 = b2 = 0.0
        for ox, oy, l1, l2, l3, beta, at, wn, rf in chains:
            gam = beta + phi
            cg, sg = math.cos(gam), math.sin(gam)
            cx, cy = x + l3 * cg, y + l3 * sg
            dx, dy = cx - ox, cy - oy
            d = math.hypot(dx, dy)
            c = (l1 * l1 + d * d - l2 * l2) / (2 * l1 * d)
            if not -1.0 < c < 1.0:
                return None
            if model == "servo":
                al = math.atan2(dy, dx) + mode * math.acos(c)
                al = rf + (al - rf + math.pi) % two_pi - math.pi
            else:
                al = at
            ca, sa = math.cos(al), math.sin(al)
            ex, ey = cx - ox - l1 * ca, cy - oy - l1 * sa
            ln = math.hypot(ex, ey)
            ex, ey = ex / ln, ey / ln
            j0, j1, j2 = ex, ey, l3 * (cg * ey - sg * ex)
            if model == "servo":
                s = l1 * (ca * ey - sa * ex)
                if abs(s) < 1e-12:
                    return None
                j0, j1, j2 = j0 / s, j1 / s, j2 / s
                r = (al - at + math.pi) % two_pi - math.pi
            else:
                r = ln - l2
            h00 += wn * j0 * j0; h01 += wn * j0 * j1; h02 += wn * j0 * j2  # noqa: E702
            h11 += wn * j1 * j1; h12 += wn * j1 * j2; h22 += wn * j2 * j2  # noqa: E702
            b0 += wn * j0 * r; b1 += wn * j1 * r; b2 += wn * j2 * r  # noqa: E702
        c00 = h11 * h22 - h12 * h12
        c01 = h12 * h02 - h01 * h22
        c02 = h01 * h12 - h11 * h02
        det = h00 * c00 + h01 * c01 + h02 * c02
        if not abs(det) > 0.0:
            return None
        c11 = h00 * h22 - h02 * h02
        c12 = h01 * h02 - h00 * h12
        c22 = h00 * h11 - h01 * h01
        sx = -(c00 * b0 + c01 * b1 + c02 * b2) / det
        sy = -(c01 * b0 + c11 * b1 + c12 * b2) / det
        sp = -(c02 * b0 + c12 * b1 + c22 * b2) / det
        cap = max(1.0, math.hypot(sx, sy) / 50.0, abs(sp) / 0.2)  # same 50 mm / 0.2 rad cap as batched
        if not math.isfinite(cap):
            return None
        sx, sy, sp = sx / cap, sy / cap, sp / cap
        x, y, phi = x + sx, y + sy, phi + sp
        if math.hypot(sx, sy) + abs(sp) * g.L3_mm < tol:
            return np.array([x, y, phi])
    return None


def _objective(g: Geometry, model: str, alpha_true: npt.NDArray[np.float64], w: npt.NDArray[np.float64],
               p: npt.NDArray[np.float64], mode: int) -> tuple[float, npt.NDArray[np.float64]]:
    """Weighted sum of squared chain residuals at one pose, and its exact gradient (3,)."""
    r, jac, cos_arg = _terms(g, p[None, :], alpha_true[None, :], model, mode)
    if np.any(np.abs(cos_arg) > 1):
        return np.inf, np.zeros(3)
    return float(np.sum(w * r[0] ** 2)), 2.0 * (jac[0] * w[:, None]).T @ r[0]


def _fallback_minimise(g: Geometry, model: str, alpha_true: npt.NDArray[np.float64], w: npt.NDArray[np.float64],
                       start: npt.NDArray[np.float64], mode: int, tol: float = FORWARD_TOL_MM) -> npt.NDArray[np.float64] | None:
    """BFGS, then Newton on the exact gradient (Hessian by central differences) for one row.

    Returns the stationary pose, or None when the Newton step does not fall below ``tol``.
    """
    from scipy.optimize import minimize

    f = lambda p: _objective(g, model, alpha_true, w, p, mode)  # noqa: E731
    p = minimize(f, start, jac=True, method="BFGS", options={"gtol": 1e-14, "maxiter": 500}).x
    h_fd = 1e-5
    for _ in range(20):
        _, grad = f(p)
        hess = np.stack([(f(p + e)[1] - f(p - e)[1]) / (2 * h_fd) for e in np.eye(3) * h_fd], axis=1)
        if not (np.all(np.isfinite(grad)) and np.all(np.isfinite(hess))):
            return None
        try:
            step = -np.linalg.solve(0.5 * (hess + hess.T), grad)
        except np.linalg.LinAlgError:  # flat or singular: no isolated equilibrium here
            return None
        p = p + step
        if np.hypot(step[0], step[1]) + abs(step[2]) * g.L3_mm < tol:
            return p
    return None


def forward(
    geometry: Geometry,
    alpha_cmd: npt.ArrayLike,
    *,
    model: str = "servo",
    stiffness: npt.ArrayLike | None = None,
    mode: int = 1,
    initial: npt.ArrayLike | None = None,
    tol: float = FORWARD_TOL_MM,
    max_iter: int = FORWARD_MAX_ITER,
) -> npt.NDArray[np.float64]:
    """The pose where the robot settles for commanded angles ``alpha_cmd``.

    alpha_cmd: shape (4,) or (n, 4) [rad], encoder angles; the true link rest angle is
    ``alpha_cmd + dalpha``. model: ``"servo"`` (SPEC §5 compliant equilibrium) or ``"link"``
    (the paper's Je, see module doc). stiffness: servo stiffnesses k_n, shape (4,), only their
    ratios matter (default equal). initial: starting pose(s) (default home).
    Returns poses, shape (3,) or (n, 3) [mm, mm, rad].

    Solved by batched Gauss-Newton on the stationarity condition; its fixed point is the
    exact minimiser. Raises :class:`WorkspaceError` naming the chain when the commands
    cannot be reached, never a NaN.
    """
    if model not in ("servo", "link"):
        raise InputError(f"model must be 'servo' or 'link', got {model!r}")
    a, single = as_batch(alpha_cmd, N_CHAINS, "alpha_cmd")
    n = a.shape[0]
    g = geometry
    k = np.ones(N_CHAINS) if stiffness is None else np.asarray(stiffness, dtype=np.float64)
    if k.shape != (N_CHAINS,) or not np.all(k > 0):
        raise InputError(f"stiffness: expected 4 positive values, got {stiffness!r}")
    w = k / k.mean()
    alpha_true = a + g.dalpha[None, :]
    if initial is None:
        pose = _linear_start(g, alpha_true, mode)
    else:
        pose = np.array(np.broadcast_to(np.asarray(initial, dtype=np.float64), (n, 3)))
    if n <= FAST_PATH_ROWS:
        fast = [_forward_one(g, alpha_true[i], pose[i], w, model, mode, tol) for i in range(n)]
        for i, q in enumerate(fast):
            if q is not None:
                pose[i] = q
        todo = np.array([i for i, q in enumerate(fast) if q is None], dtype=int)
    else:
        todo = np.arange(n)
    if todo.size == 0:  # every row converged in the plain-float solver, in reach at each iterate
        return pose[0] if single else pose
    active = todo
    failed = np.zeros(n, dtype=bool)
    prev_pose = pose.copy()
    prev_obj = np.full(n, np.inf)
    prev_step = np.zeros((n, 3))
    with np.errstate(all="ignore"):
        for _ in range(max_iter):
            p = pose[active]
            r, jac, cos_arg = _terms(g, p, alpha_true[active], model, mode)
            obj = np.sum(w * r ** 2, axis=1)
            # Backtracking: a Gauss-Newton step that raised the objective (or left the reachable
            # set) is halved from the previous pose instead; far from the solution GN can overshoot.
            worse = ~(obj <= prev_obj[active] * (1 + 1e-9) + 1e-30) | (np.abs(cos_arg) > 1).any(axis=1)
            acc = active[~worse]
            rej = active[worse]
            step = -_solve_normal(jac[~worse], r[~worse], w)
            scale = np.maximum(1.0, np.maximum(np.hypot(step[:, 0], step[:, 1]) / 50.0, np.abs(step[:, 2]) / 0.2))
            step /= scale[:, None]  # cap a step at 50 mm / 0.2 rad
            bad = ~np.all(np.isfinite(step), axis=1)
            failed[acc[bad]] = True
            ok = acc[~bad]
            prev_pose[ok], prev_obj[ok], prev_step[ok] = pose[ok], obj[~worse][~bad], step[~bad]
            pose[ok] = pose[ok] + step[~bad]
            prev_step[rej] *= 0.5
            pose[rej] = prev_pose[rej] + prev_step[rej]
            size_ok = np.hypot(step[~bad, 0], step[~bad, 1]) + np.abs(step[~bad, 2]) * g.L3_mm
            size_rej = np.hypot(prev_step[rej, 0], prev_step[rej, 1]) + np.abs(prev_step[rej, 2]) * g.L3_mm
            done = np.concatenate([ok[size_ok < tol], rej[size_rej < tol]])
            pose[rej[size_rej < tol]] = prev_pose[rej[size_rej < tol]]
            active = np.setdiff1d(np.concatenate([ok, rej]), done, assume_unique=True)
            if active.size == 0:
                break
    for i in active:  # large-residual rows where Gauss-Newton crawls: quasi-Newton on the objective
        sol = _fallback_minimise(g, model, alpha_true[i], w, prev_pose[i], mode)
        if sol is None:
            failed[i] = True
        else:
            pose[i] = sol
    state = chain_state(g, pose, mode)
    if failed.any():
        i = int(np.flatnonzero(failed)[0])
        chain = int(np.argmax(np.abs(state.cos_arg[i]))) + 1
        raise WorkspaceError(
            f"alpha_cmd row {i} ({', '.join(f'{v:.6g}' for v in a[i])} rad): forward kinematics found no settled "
            f"pose in {max_iter} iterations; the commands are likely out of the workspace (chain {chain} is "
            f"closest to its reach limit, law-of-cosines argument {state.cos_arg[i, chain - 1]:.4f})",
            chain=chain, index=i,
        )
    _check_reach(state.cos_arg, "alpha_cmd", a)
    return pose[0] if single else pose
