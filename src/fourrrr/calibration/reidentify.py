"""Re-identification of the geometry jointly with a linear per-chain joint error.

A geometric calibration run on data with periodic joint errors absorbs part of them into wrong
(mm-sized) geometric parameters, and relative to that model the residual is no longer a function of
the joint angles alone (measured: 30 µm of misfit on robot ``paper#0``). :func:`reidentify` fits the
geometry together with a linear joint-error term ``eps_n = Φ_n(alpha_n) c_n`` on a basis Φ of each
chain's angle (the residual MLP's Fourier basis), so that what is left is.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from fourrrr.calibration.identification import check_command_width
from fourrrr.measure import parameter_scale, row_weights
from fourrrr.model import forward
from fourrrr.model.error_model import transfer_matrix
from fourrrr.model.geometry import Geometry

EPS_SCALE_RAD = 1e-3  # unit of the joint-error coefficients (and of the residual MLP's output) [rad]
REID_ITER = 8
REID_RIDGE_GEOM = 1.0  # Tikhonov weight on the scaled geometric parameters (noise-weighted units)
REID_RIDGE_EPS = 1e-3  # Tikhonov weight on the linear coefficients [per unit of EPS_SCALE_RAD]
REID_STEP_TOL = 1e-8  # stop when the largest scaled geometric step is below this [mm]


class JointBasis(Protocol):
    """A basis of functions of each chain's joint angle: (..., n) [rad] -> (..., n, width)."""

    @property
    def width(self) -> int: ...

    def __call__(self, alpha: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]: ...


@dataclass(frozen=True)
class Reidentification:
    geometry: Geometry
    coef: npt.NDArray[np.float64]  # (n, width) linear joint-error coefficients per chain [EPS_SCALE_RAD]
    fit_rms: float  # noise-weighted RMS residual of the last linearised fit [-]
    iterations: int


def reidentify(
    start: Geometry,
    alpha_cmd: npt.NDArray[np.float64],
    measured: npt.NDArray[np.float64],
    features: JointBasis,
    iterations: int = REID_ITER,
    ridge_geom: float = REID_RIDGE_GEOM,
    ridge_eps: float = REID_RIDGE_EPS,
) -> Reidentification:
    """Geometry identified jointly with a linear per-chain joint error.

    Model: ``measured = forward(g(d), alpha_cmd + eps(alpha_cmd + dalpha))``, eps_n = Φ_n c_n.
    alpha_cmd: (m, n) [rad] for the n chains of ``start``'s robot; measured: (m, 3) [mm, mm, rad].
    Gauss-Newton from ``start`` with
    noise-weighted rows and Tikhonov on the absolute (scaled) parameters and the coefficients, so
    the rank-deficient directions of a phi = 0 plan stay put.
    """
    alpha_cmd = np.asarray(alpha_cmd, dtype=np.float64)
    check_command_width(alpha_cmd, start)
    scale = parameter_scale(start.n_chains)
    w = row_weights(1)
    model = start
    nc, nf = start.n_chains, features.width
    c = np.zeros(nc * nf)
    fit = np.nan
    it = 0
    pen = np.concatenate([np.full(scale.size, ridge_geom), np.full(c.size, ridge_eps)])
    for it in range(1, iterations + 1):  # noqa: B007 - `it` is the iteration count reported after the loop
        phi = features(alpha_cmd + model.dalpha[None, :])  # (m, n, nf)
        eps = EPS_SCALE_RAD * np.einsum("ncf,cf->nc", phi, c.reshape(nc, nf))
        pred = forward(model, alpha_cmd + eps, initial=measured)
        r = measured - pred
        jj = transfer_matrix(model, pred, weighted=True)
        je = EPS_SCALE_RAD * np.einsum("nic,ncf->nicf", jj[:, :, model.dalpha_index], phi).reshape(len(pred), 3, -1)
        a = np.concatenate([jj / scale[None, None, :], je], axis=-1) * w[None, :, None]
        a = a.reshape(-1, a.shape[-1])
        b = (r * w).reshape(-1)
        cur = np.concatenate([model.errors * scale, c])
        step = np.linalg.solve(a.T @ a + np.diag(pen), a.T @ b - pen * cur)
        fit = float(np.sqrt(np.mean((b - a @ step) ** 2)))
        model = model.with_errors(model.errors + step[: scale.size] / scale)
        c = c + step[scale.size :]
        if np.max(np.abs(step[: scale.size])) < REID_STEP_TOL:
            break
    return Reidentification(model, c.reshape(nc, nf), fit, it)
