"""The analytic batch's equilibrium, compiled row by row with numba where numba is installed.

:class:`fourrrr.robots.analytic_batch.AnalyticBatch` settles its rows with numpy, one array operation
at a time over all rows: at the vector env's sizes (256 robots × 4 chains) each operation costs more in
numpy's per-call overhead than in arithmetic, and the ~20 Gauss-Newton iterations a step (over up to
four clearance passes) cost ~170 such calls each. This module does the same arithmetic as scalar loops
over rows and chains, compiled by numba: the clearance passes, the batched Gauss-Newton with its
step-cap and conditioning checks, the servo torques and the pin side switch, formula for formula as
``AnalyticBatch._settle``'s numpy path writes them, so that a row gets the same pose to the equilibrium
solver's tolerance (on the machines measured: the same bits, docs/environment.md).

A row that the numpy path would hand to the robot's scalar solver in any pass (a capped step, an
ill-conditioned or singular normal matrix, out of reach, not settled in ``BATCH_ITERATIONS``) is
flagged here instead, and the batch solves it again from the start by the numpy path, which gives a
row the same result whatever else is in its batch.

numba is an optional dependency (the ``fast`` extra, and the test extra): without it, or where it is
installed but does not import (a numba built for another numpy: a RuntimeWarning says why),
:func:`kernel_available` is False and the batch keeps its numpy path. The first call in a process
compiles the kernel (~2-3 s); nothing is cached on disk, so nothing is written beside the package.
"""

from __future__ import annotations

import importlib.util
import math
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt

from fourrrr.robots.batch_terms import TWO_PI

FloatArray = npt.NDArray[np.float64]

_available: bool | None = None  # kernel_available's answer, once asked

INV_TWO_PI = 1.0 / TWO_PI  # as the numpy path's wrap_near multiplies by it

_compiled: Callable[..., Any] | None = None


def kernel_available() -> bool:
    """Whether numba imports here, so that :func:`settle_rows` can run (asked once per process; a numba
    that is installed but fails to import warns once, naming the reason, and counts as absent)."""
    global _available
    if _available is None:
        _available = False
        if importlib.util.find_spec("numba") is not None:
            try:
                import numba  # noqa: F401  (its import checks its numpy and llvmlite)

                _available = True
            except Exception as exc:  # numba raises ImportError, or others, for a numpy it was not built for
                warnings.warn(
                    f"numba is installed but does not import ({type(exc).__name__}: {exc}); the vector env's "
                    "batched solve runs its numpy path",
                    RuntimeWarning,
                    stacklevel=2,
                )
    return _available


def settle_rows(
    start: FloatArray,
    alpha_true: FloatArray,
    rest: FloatArray,
    side: FloatArray,
    dl2: FloatArray,
    clearance: FloatArray,
    chain: FloatArray,
    description: FloatArray,
    kabs: FloatArray,
    limits: FloatArray,
    counts: tuple[int, int],
) -> tuple[FloatArray, FloatArray, npt.NDArray[np.bool_]]:
    """The equilibria of k rows of n chains, through every clearance pass; compiled on first call.

    start (k, 3) [mm, mm, rad]: the first iterate of each row. alpha_true, rest (k, n) [rad]: the link
    angles the servos hold (``forward``'s target) and the rest angles (the torques' reference).
    side (k, n): the pins' sides, updated in place as the robot updates them. dl2 (k, n) [mm]: the followers'
    length errors. clearance (k,) [mm]: each row's effective radial clearance. chain (6, k, n): base x,
    base y [mm], L1, L3 [mm], cos and sin of beta. description (5, n): working mode, the angles'
    unwrapping centre [rad], servo weight, whether the weights are all one (first entry), the
    followers' nominal length [mm]. kabs
    (k, n): servo stiffnesses [kg·mm²/s²/rad]. limits: orientation arc [mm/rad], tolerance [mm], step
    caps [mm, rad], the conditioning threshold [-], the pin's float force [kg·mm/s²]. counts:
    (Gauss-Newton iterations, clearance passes).

    Returns poses (k, 3), torques (k, n) [kg·mm²/s²] and a flag (k,) for the rows the scalar solver
    decides (their pose, torque and side are left for the caller to replace).
    """
    global _compiled, _chain_terms
    if _compiled is None:
        import numba  # an optional dependency: imported (and the kernel compiled) only when used

        # error_model="numpy": a division by zero gives inf or nan as numpy's does, and the checks
        # that follow flag the row. The helper is compiled first: the kernel calls it by this name.
        jit = numba.njit(nogil=True, error_model="numpy", cache=False)
        _chain_terms = jit(_chain_terms)
        _compiled = jit(_settle_rows)
    result: tuple[FloatArray, FloatArray, npt.NDArray[np.bool_]] = _compiled(
        start, alpha_true, rest, side, dl2, clearance, chain, description, kabs, limits, counts[0], counts[1]
    )
    return result


def _chain_terms(
    p0: float,
    p1: float,
    cp: float,
    sp: float,
    ox: float,
    oy: float,
    l1: float,
    l3: float,
    cb: float,
    sb: float,
    l2: float,
    md: float,
    ref: float,
) -> tuple[float, float, float, float, float, float, float, float]:
    """One chain of ``BatchRows.terms`` at pose (p0, p1) with cos and sin of phi (cp, sp): the law-of-
    cosines argument, alpha [rad], the unit follower direction (ex, ey), cos and sin of gamma and of
    alpha. numba compiles it (and inlines it into the kernel)."""
    cg = cb * cp - sb * sp
    sg = sb * cp + cb * sp
    dx = p0 + l3 * cg - ox
    dy = p1 + l3 * sg - oy
    dist = math.sqrt(dx * dx + dy * dy)
    cos_arg = (l1 * l1 + dist * dist - l2 * l2) / (2 * l1 * dist)
    c = min(max(cos_arg, -1.0), 1.0)
    a = math.atan2(dy, dx) + md * math.acos(c)
    alpha = a - TWO_PI * math.floor((a - ref + math.pi) * INV_TWO_PI)
    ux, uy, sn = dx / dist, dy / dist, md * math.sqrt(1.0 - c * c)
    ca, sa = ux * c - uy * sn, uy * c + ux * sn
    ex, ey = (dx - l1 * ca) / l2, (dy - l1 * sa) / l2
    return cos_arg, alpha, ex, ey, cg, sg, ca, sa


def _settle_rows(
    start: FloatArray,
    alpha_true: FloatArray,
    rest: FloatArray,
    side: FloatArray,
    dl2: FloatArray,
    clearance: FloatArray,
    chain: FloatArray,
    description: FloatArray,
    kabs: FloatArray,
    limits: FloatArray,
    iters: int,
    passes: int,
) -> tuple[FloatArray, FloatArray, npt.NDArray[np.bool_]]:
    # numba compiles this; every expression is written as analytic_batch's numpy path writes it
    # (BatchRows.terms, _equilibrium, _torque_tension, _settle_numpy), operand for operand, so that the
    # floating-point results agree
    k, n = rest.shape
    arc, tol, cap_mm, cap_rad, ill, float_force = limits[0], limits[1], limits[2], limits[3], limits[4], limits[5]
    ox, oy, l1, l3, cb, sb = chain[0], chain[1], chain[2], chain[3], chain[4], chain[5]
    md, ref, w, l2_nominal = description[0], description[1], description[2], description[4]
    unit_weights = description[3, 0] != 0.0
    pose = np.zeros((k, 3))
    torque = np.zeros((k, n))
    fallback = np.zeros(k, dtype=np.bool_)
    l2 = np.empty(n)
    new = np.empty(n)
    for i in range(k):
        p0, p1, p2 = start[i, 0], start[i, 1], start[i, 2]
        for _pass in range(passes):
            for j in range(n):
                l2[j] = l2_nominal[j] + (dl2[i, j] + 2 * clearance[i] * side[i, j])
            settled = False
            for _it in range(iters):
                cp, sp = math.cos(p2), math.sin(p2)
                h00 = h01 = h02 = h11 = h12 = h22 = b0 = b1 = b2 = 0.0
                bad = False
                for j in range(n):
                    cos_arg, alpha, ex, ey, cg, sg, ca, sa = _chain_terms(
                        p0, p1, cp, sp, ox[i, j], oy[i, j], l1[i, j], l3[i, j], cb[i, j], sb[i, j], l2[j], md[j], ref[j]
                    )
                    s = l1[i, j] * (ca * ey - sa * ex)
                    if not (abs(cos_arg) < 1.0 and abs(s) >= 1e-12):
                        bad = True
                    inv_s = 1.0 / s
                    j0, j1, j2 = ex * inv_s, ey * inv_s, l3[i, j] * (cg * ey - sg * ex) * inv_s
                    d = alpha - alpha_true[i, j]
                    r = d - TWO_PI * math.floor((d + math.pi) * INV_TWO_PI)
                    if unit_weights:
                        wj0, wj1, wj2 = j0, j1, j2
                    else:
                        wj0, wj1, wj2 = w[j] * j0, w[j] * j1, w[j] * j2
                    if j == 0:  # the numpy path's row_sum starts from the first chain's term
                        h00, h01, h02, h11, h12, h22 = wj0 * j0, wj0 * j1, wj0 * j2, wj1 * j1, wj1 * j2, wj2 * j2
                        b0, b1, b2 = wj0 * r, wj1 * r, wj2 * r
                    else:
                        h00 += wj0 * j0
                        h01 += wj0 * j1
                        h02 += wj0 * j2
                        h11 += wj1 * j1
                        h12 += wj1 * j2
                        h22 += wj2 * j2
                        b0 += wj0 * r
                        b1 += wj1 * r
                        b2 += wj2 * r
                c00, c01, c02 = h11 * h22 - h12 * h12, h12 * h02 - h01 * h22, h01 * h12 - h11 * h02
                c11, c12, c22 = h00 * h22 - h02 * h02, h01 * h02 - h00 * h12, h00 * h11 - h01 * h01
                det = h00 * c00 + h01 * c01 + h02 * c02
                sx = -(c00 * b0 + c01 * b1 + c02 * b2) / det
                sy = -(c01 * b0 + c11 * b1 + c12 * b2) / det
                sphi = -(c02 * b0 + c12 * b1 + c22 * b2) / det
                cap = max(1.0, max(math.hypot(sx, sy) / cap_mm, abs(sphi) / cap_rad))
                trace = (h00 + h11 + h22) / 3.0
                if bad or not (abs(det) > 0.0 and cap == 1.0 and abs(det) > ill * trace**3.0):
                    break  # the robot's own solver decides this row
                p0, p1, p2 = p0 + sx, p1 + sy, p2 + sphi
                if math.hypot(sx, sy) + abs(sphi) * arc < tol:
                    settled = True
                    break
            if not settled:
                fallback[i] = True
                break
            # the settled pose: its reach, the servo torques and the followers' tensions
            cp, sp = math.cos(p2), math.sin(p2)
            for j in range(n):
                cos_arg, alpha, ex, ey, _, _, ca, sa = _chain_terms(
                    p0, p1, cp, sp, ox[i, j], oy[i, j], l1[i, j], l3[i, j], cb[i, j], sb[i, j], l2[j], md[j], ref[j]
                )
                if not abs(cos_arg) <= 1.0:
                    fallback[i] = True
                t = kabs[i, j] * (rest[i, j] - alpha)
                torque[i, j] = t
                tension = -t / (l1[i, j] * (ca * ey - sa * ex))
                if abs(tension) > float_force:
                    new[j] = 1.0 if tension > 0.0 else -1.0
                else:
                    new[j] = side[i, j]
            if fallback[i]:
                break
            pose[i, 0], pose[i, 1], pose[i, 2] = p0, p1, p2
            moved = False
            if clearance[i] != 0.0:
                for j in range(n):
                    moved = moved or new[j] != side[i, j]
                    side[i, j] = new[j]
            if not moved:
                break
    return pose, torque, fallback
