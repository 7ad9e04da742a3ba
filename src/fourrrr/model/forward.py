"""Forward kinematics of a planar n-RRR: the pose where the robot settles for commanded angles (SPEC §5, §11).

With n >= 4 chains the robot is redundant (n servos, 3 DOF), so with geometric errors no pose
satisfies every chain exactly. Two compliance models (see :mod:`fourrrr.model.kinematics`):
``"servo"`` (the stiffness-weighted equilibrium, default) and ``"link"`` (the paper's Je). With
n = 3 both are the exact forward kinematics: the residuals vanish at the solution, and the
iteration from the previous pose (``initial``) finds the assembly nearest it. Gauss-Newton,
batched, with a plain-float path for a few commands and a scipy minimisation as the fallback.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from fourrrr.errors import InputError, WorkspaceError
from fourrrr.model.description import RobotDescription
from fourrrr.model.geometry import Geometry
from fourrrr.model.kinematics import (
    alpha_columns,
    as_batch,
    chain_state,
    check_reach,
    in_reach,
    reach_text,
    servo_jacobian,
    wrap_angle,
)

FORWARD_TOL_MM = 1e-9  # Gauss-Newton stops when the step is below this [mm, mm*rad scale]
FORWARD_MAX_ITER = 30
FAST_PATH_ROWS = 8  # up to this many commands go through the plain-float solver first
STEP_CAP_MM, STEP_CAP_RAD = 50.0, 0.2  # one Gauss-Newton step at most [mm], [rad]: far from the solution GN overshoots


def _solve_normal(
    jac: npt.NDArray[np.float64], r: npt.NDArray[np.float64], w: npt.NDArray[np.float64]
) -> npt.NDArray[np.float64]:
    """Weighted least-squares step (JᵀWJ)⁻¹JᵀWr for a batch of n×3 systems, shape (m, 3).

    Explicit 3×3 cofactor inverse: ~5× faster than batched ``np.linalg.solve`` here. The sums over
    the chains run in chain order, one vectorised add per chain: a row's step does not depend on
    the other rows in the batch, nor on how numpy's reductions group their terms.
    """
    jw = jac * w[None, :, None]
    prod = jw[:, :, :, None] * jac[:, :, None, :]  # (m, n, 3, 3): w_n J_ni J_nj
    rhs = jw * r[:, :, None]  # (m, n, 3): w_n J_ni r_n
    h, b = prod[:, 0], rhs[:, 0]
    for k in range(1, jac.shape[1]):
        h, b = h + prod[:, k], b + rhs[:, k]
    h00, h01, h02 = h[:, 0, 0], h[:, 0, 1], h[:, 0, 2]
    h10, h11, h12 = h[:, 1, 0], h[:, 1, 1], h[:, 1, 2]
    h20, h21, h22 = h[:, 2, 0], h[:, 2, 1], h[:, 2, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    c00 = h11 * h22 - h12 * h21
    c01 = h12 * h20 - h10 * h22
    c02 = h10 * h21 - h11 * h20
    c11 = h00 * h22 - h02 * h20
    c12 = h01 * h20 - h00 * h21
    c22 = h00 * h11 - h01 * h10
    det = h00 * c00 + h01 * c01 + h02 * c02
    x = np.empty((jac.shape[0], 3))
    x[:, 0] = (c00 * b0 + c01 * b1 + c02 * b2) / det
    x[:, 1] = (c01 * b0 + c11 * b1 + c12 * b2) / det
    x[:, 2] = (c02 * b0 + c12 * b1 + c22 * b2) / det
    return x


def _home_pinv(robot: RobotDescription, mode: int) -> npt.NDArray[np.float64]:
    g = Geometry.nominal(robot)
    jac = servo_jacobian(g, chain_state(g, np.zeros((1, 3)), mode))[0]
    return np.linalg.pinv(jac)


_HOME_PINV: dict[tuple[RobotDescription, int], npt.NDArray[np.float64]] = {}


def linear_start(g: Geometry, alpha_true: npt.NDArray[np.float64], mode: int) -> npt.NDArray[np.float64]:
    """First guess: the nominal robot's home Jacobian applied to the angle change."""
    key = (g.robot, mode)
    if key not in _HOME_PINV:
        _HOME_PINV[key] = _home_pinv(g.robot, mode)
    return wrap_angle(alpha_true - g.robot.home_alpha(mode)[None, :]) @ _HOME_PINV[key].T


def _terms(
    g: Geometry, p: npt.NDArray[np.float64], alpha_true: npt.NDArray[np.float64], model: str, mode: int
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Residuals (m, n), their pose Jacobian (m, n, 3) and the law-of-cosines arguments (m, n).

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
    cos_arg = (g.L1**2 + dist**2 - g.L2**2) / (2 * g.L1 * dist)
    if model == "servo":
        ref = g.robot.home_alpha(mode)
        # minimum(maximum()) is np.clip without its Python wrapper: this loop is overhead-bound
        alpha = np.arctan2(dy, dx) + (mode * g.mode) * np.arccos(np.minimum(np.maximum(cos_arg, -1.0), 1.0))
        alpha = ref + wrap_angle(alpha - ref)
        r = wrap_angle(alpha - alpha_true)
    else:
        alpha = alpha_true
    ca, sa = np.cos(alpha), np.sin(alpha)
    ex, ey = cx - (ox + g.L1 * ca), cy - (oy + g.L1 * sa)
    length = np.hypot(ex, ey)
    ex, ey = ex / length, ey / length
    s_tg = cg * ey - sg * ex  # sin(θ - γ)
    jac = np.empty((*ex.shape, 3))  # filled by column: np.stack costs more than the arithmetic here
    jac[..., 0], jac[..., 1], jac[..., 2] = ex, ey, g.L3 * s_tg
    if model == "servo":
        with np.errstate(divide="ignore", invalid="ignore"):  # a stretched chain (sin(θ - α) = 0) is
            jac = jac / (g.L1 * (ca * ey - sa * ex))[..., None]  # singular: inf, which the caller refuses
    else:
        r = length - g.L2
    return r, jac, cos_arg


def _forward_one(
    g: Geometry,
    alpha_true: npt.NDArray[np.float64],
    start: npt.NDArray[np.float64],
    w: npt.NDArray[np.float64],
    model: str,
    mode: int,
    tol: float,
) -> npt.NDArray[np.float64] | None:
    """Plain-float Gauss-Newton for one command (a single move: ~10x less overhead than numpy).

    Returns the pose, or None when it does not converge quickly (the batched solver, with
    its line search and fallback, then decides).
    """
    ref = g.robot.home_alpha(mode)
    chain_mode = mode * g.mode
    chains = [
        (*c[:6], float(alpha_true[n]), float(w[n]), float(ref[n]), float(chain_mode[n]))
        for n, c in enumerate(g.chain_constants())
    ]
    x, y, phi = (float(v) for v in start)
    two_pi = 2 * math.pi
    arc = g.orientation_arc_mm_per_rad
    for _ in range(12):
        h00 = h01 = h02 = h11 = h12 = h22 = b0 = b1 = b2 = 0.0
        for ox, oy, l1, l2, l3, beta, at, wn, rf, md in chains:
            gam = beta + phi
            cg, sg = math.cos(gam), math.sin(gam)
            cx, cy = x + l3 * cg, y + l3 * sg
            dx, dy = cx - ox, cy - oy
            d = math.hypot(dx, dy)
            c = (l1 * l1 + d * d - l2 * l2) / (2 * l1 * d)
            if not -1.0 < c < 1.0:
                return None
            if model == "servo":
                al = math.atan2(dy, dx) + md * math.acos(c)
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
            h00 += wn * j0 * j0
            h01 += wn * j0 * j1
            h02 += wn * j0 * j2  # noqa: E702
            h11 += wn * j1 * j1
            h12 += wn * j1 * j2
            h22 += wn * j2 * j2  # noqa: E702
            b0 += wn * j0 * r
            b1 += wn * j1 * r
            b2 += wn * j2 * r  # noqa: E702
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
        cap = max(1.0, math.hypot(sx, sy) / STEP_CAP_MM, abs(sp) / STEP_CAP_RAD)  # the batched solver's cap
        if not math.isfinite(cap):
            return None
        sx, sy, sp = sx / cap, sy / cap, sp / cap
        x, y, phi = x + sx, y + sy, phi + sp
        if math.hypot(sx, sy) + abs(sp) * arc < tol:
            return np.array([x, y, phi])
    return None


def _objective(
    g: Geometry,
    model: str,
    alpha_true: npt.NDArray[np.float64],
    w: npt.NDArray[np.float64],
    p: npt.NDArray[np.float64],
    mode: int,
) -> tuple[float, npt.NDArray[np.float64]]:
    """Weighted sum of squared chain residuals at one pose, and its exact gradient (3,)."""
    r, jac, cos_arg = _terms(g, p[None, :], alpha_true[None, :], model, mode)
    if np.any(np.abs(cos_arg) > 1):
        return np.inf, np.zeros(3)
    return float(np.sum(w * r[0] ** 2)), 2.0 * (jac[0] * w[:, None]).T @ r[0]


def _fallback_minimise(
    g: Geometry,
    model: str,
    alpha_true: npt.NDArray[np.float64],
    w: npt.NDArray[np.float64],
    start: npt.NDArray[np.float64],
    mode: int,
    tol: float = FORWARD_TOL_MM,
) -> npt.NDArray[np.float64] | None:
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
        if np.hypot(step[0], step[1]) + abs(step[2]) * g.orientation_arc_mm_per_rad < tol:
            return p
    return None


def _gauss_newton(
    g: Geometry,
    model: str,
    mode: int,
    alpha_true: npt.NDArray[np.float64],
    w: npt.NDArray[np.float64],
    pose: npt.NDArray[np.float64],
    prev_pose: npt.NDArray[np.float64],
    failed: npt.NDArray[np.bool_],
    rows: npt.NDArray[np.intp],
    tol: float,
    max_iter: int,
) -> npt.NDArray[np.intp]:
    """Batched Gauss-Newton with backtracking on ``rows`` of ``pose`` (m, 3), in place.

    Marks in ``failed`` (m,) the rows whose step became non-finite, leaves in ``prev_pose`` each
    row's last accepted pose, and returns the rows still moving after ``max_iter`` iterations.
    Every iteration computes the whole working set and selects per row with masks (fancy indexing
    costs more than the arithmetic of a few hundred rows); the set is compacted when fewer than
    half its rows still move. A row's arithmetic does not depend on the others in the set.
    """
    arc = g.orientation_arc_mm_per_rad
    idx = rows
    p, p_prev = pose[idx], prev_pose[idx]
    obj_prev = np.full(idx.size, np.inf)
    s_prev = np.zeros((idx.size, 3))
    a_true = alpha_true[idx]
    live = np.ones(idx.size, dtype=bool)
    with np.errstate(all="ignore"):
        for _ in range(max_iter):
            r, jac, cos_arg = _terms(g, p, a_true, model, mode)
            obj = (w * r**2).sum(axis=1)
            # Backtracking: a Gauss-Newton step that raised the objective (or left the reachable
            # set) is halved from the previous pose instead; far from the solution GN can overshoot.
            worse = ~(obj <= obj_prev * (1 + 1e-9) + 1e-30) | (np.abs(cos_arg) > 1).any(axis=1)
            step = -_solve_normal(jac, r, w)
            scale = np.maximum(
                1.0, np.maximum(np.hypot(step[:, 0], step[:, 1]) / STEP_CAP_MM, np.abs(step[:, 2]) / STEP_CAP_RAD)
            )
            step /= scale[:, None]
            finite = np.isfinite(step).all(axis=1)
            acc, rej = live & ~worse, live & worse
            failed[idx[acc & ~finite]] = True
            ok = acc & finite
            ok3, rej3 = ok[:, None], rej[:, None]
            p_prev = np.where(ok3, p, p_prev)
            obj_prev = np.where(ok, obj, obj_prev)
            s_prev = np.where(ok3, step, np.where(rej3, s_prev * 0.5, s_prev))
            moved = np.where(ok3, p + step, np.where(rej3, p_prev + s_prev, p))
            size = np.hypot(s_prev[:, 0], s_prev[:, 1]) + np.abs(s_prev[:, 2]) * arc
            done = (ok | rej) & (size < tol)
            p = np.where((rej & done)[:, None], p_prev, moved)
            live = (ok | rej) & ~done
            if not live.any():
                break
            if 2 * np.count_nonzero(live) < idx.size:  # compact: the settled rows leave the working set
                pose[idx], prev_pose[idx] = p, p_prev
                idx, p, p_prev, obj_prev, s_prev, a_true = (x[live] for x in (idx, p, p_prev, obj_prev, s_prev, a_true))
                live = live[live]
    pose[idx], prev_pose[idx] = p, p_prev
    return idx[live]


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

    alpha_cmd: shape (n,) or (m, n) [rad] for the robot's n chains, encoder angles; the true
    link rest angle is ``alpha_cmd + dalpha``. model: ``"servo"`` (SPEC §5 compliant equilibrium)
    or ``"link"`` (the paper's Je, see module doc). stiffness: servo stiffnesses k_n, shape (n,),
    only their ratios matter (default: the robot description's); the servo model's weights (the
    link model's chains weigh the same). initial: starting pose(s)
    (default: the nominal home Jacobian's linear guess; for a 3RRR pass the previous pose to stay
    on its assembly). Returns poses, shape (3,) or (m, 3) [mm, mm, rad].

    Solved by batched Gauss-Newton on the stationarity condition; its fixed point is the
    exact minimiser. Raises :class:`WorkspaceError` naming the chain when the commands
    cannot be reached, never a NaN.
    """
    if model not in ("servo", "link"):
        raise InputError(f"model must be 'servo' or 'link', got {model!r}")
    g = geometry
    nc = g.n_chains
    a, single = as_batch(alpha_cmd, nc, "alpha_cmd", columns=alpha_columns(nc))
    n = a.shape[0]
    k = g.stiffness if stiffness is None else np.asarray(stiffness, dtype=np.float64)
    if k.shape != (nc,) or not np.all(k > 0):
        raise InputError(f"stiffness: expected {nc} positive values (one per chain), got {stiffness!r}")
    # The servo model weighs each chain by its servo's stiffness; in the link model the servos are
    # rigid and the follower links equally compliant, so the chains weigh the same (the paper's Je).
    w = k / k.mean() if model == "servo" else np.ones(nc)
    alpha_true = a + g.dalpha[None, :]
    if initial is None:
        pose = linear_start(g, alpha_true, mode)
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
    failed = np.zeros(n, dtype=bool)
    prev_pose = pose.copy()
    active = _gauss_newton(g, model, mode, alpha_true, w, pose, prev_pose, failed, todo, tol, max_iter)
    for i in active:  # large-residual rows where Gauss-Newton crawls: quasi-Newton on the objective
        sol = _fallback_minimise(g, model, alpha_true[i], w, prev_pose[i], mode)
        if sol is None:
            failed[i] = True
        else:
            pose[i] = sol
    if not failed.any() and in_reach(g, pose):  # the usual end: no angles needed for a message
        return pose[0] if single else pose
    state = chain_state(g, pose, mode)
    if failed.any():
        i = int(np.flatnonzero(failed)[0])
        chain = int(np.argmax(np.abs(state.cos_arg[i]))) + 1
        raise WorkspaceError(
            f"alpha_cmd row {i} ({', '.join(f'{v:.6g}' for v in a[i])} rad): forward kinematics found no settled "
            f"pose in {max_iter} iterations; the commands are likely out of the workspace (chain {chain} is "
            f"closest to its reach limit: {reach_text(g, state, i, chain - 1)})",
            chain=chain,
            index=i,
        )
    check_reach(g, state, "alpha_cmd", a)
    return pose[0] if single else pose
