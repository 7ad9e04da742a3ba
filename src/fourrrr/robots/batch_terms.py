"""The numpy path of the analytic batch: the chain constants of some of its rows, and their terms.

:class:`BatchRows` holds what ``AnalyticBatch``'s Gauss-Newton needs of k rows, each (k, n), and
evaluates ``forward``'s chain quantities at k poses at once (:meth:`BatchRows.terms`);
:func:`wrap_near` and :func:`row_sum` are its angle unwrapping and its sum over the chains. The
compiled kernel (``analytic_kernel``) writes the same formulas for one row and chain.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

TWO_PI = 2 * np.pi


class BatchRows:
    """The chain constants of some rows of a batch, gathered once per pass, each (k, n); the
    description's (``md``, ``ref``, ``w``) are (n,), the same for every row."""

    def __init__(self, rows: npt.NDArray[np.intp], **consts: FloatArray):
        self.rows = rows
        self.ox, self.oy, self.l1, self.l3 = consts["ox"], consts["oy"], consts["l1"], consts["l3"]
        self.cb, self.sb = consts["cb"], consts["sb"]  # cos and sin of beta, computed once at the row's load
        self.md, self.ref, self.w = consts["md"], consts["ref"], consts["w"]
        self.unit_weights = bool(np.all(self.w == 1.0))  # equal servo stiffnesses: the weights drop out
        self.dalpha, self.kabs = consts["dalpha"], consts["kabs"]

    def terms(self, p: FloatArray, l2: FloatArray) -> tuple[FloatArray, ...]:
        """At poses ``p`` (k, 3) with follower lengths ``l2``: the law-of-cosines argument, alpha, the
        unit follower direction (ex, ey), cos and sin of gamma, cos and sin of alpha, each (k, n).

        The same quantities as ``forward``'s, with fewer transcendental calls (they dominate at these
        sizes): cos and sin of gamma = beta + phi and of alpha by the angle-sum identities, |C - B| =
        L2 by construction, the unwrapping by ``floor``."""
        cp, sp = np.cos(p[:, 2:3]), np.sin(p[:, 2:3])
        cg, sg = self.cb * cp - self.sb * sp, self.sb * cp + self.cb * sp
        dx, dy = p[:, 0:1] + self.l3 * cg - self.ox, p[:, 1:2] + self.l3 * sg - self.oy
        dist = np.sqrt(dx * dx + dy * dy)
        with np.errstate(divide="ignore", invalid="ignore"):
            cos_arg = (self.l1 * self.l1 + dist * dist - l2 * l2) / (2 * self.l1 * dist)
            c = np.clip(cos_arg, -1.0, 1.0)
            alpha = wrap_near(np.arctan2(dy, dx) + self.md * np.arccos(c), self.ref)
            ux, uy, sn = dx / dist, dy / dist, self.md * np.sqrt(1.0 - c * c)  # atan2's direction, sin(acos c)
            ca, sa = ux * c - uy * sn, uy * c + ux * sn
            ex, ey = (dx - self.l1 * ca) / l2, (dy - self.l1 * sa) / l2
        return cos_arg, alpha, ex, ey, cg, sg, ca, sa


def wrap_near(a: FloatArray, ref: FloatArray | float) -> FloatArray:
    """``a`` [rad] moved by whole turns to within pi of ``ref`` (``ref + wrap_angle(a - ref)``, by floor)."""
    d = a - ref
    return a - TWO_PI * np.floor((d + np.pi) * (1.0 / TWO_PI))


def row_sum(x: FloatArray) -> FloatArray:
    """Sum over the chains of (k, n) -> (k,): column by column (numpy's axis reduction costs more at n <= 8)."""
    out = x[:, 0].copy()
    for c in range(1, x.shape[1]):
        out += x[:, c]
    return out
