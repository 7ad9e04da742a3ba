"""Several structured ensembles trained as one: the cross-validation's folds.

Each fold of :func:`fourrrr.compensation.residual_mlp.training` fits the structured MLP from scratch
on its own rows, features and linear prior. A step of a small ensemble costs about the same whatever
its size (torch's per-operation overhead: 2.1 ms for 2 members, 2.4 ms for 10, measured on 2 cores),
so :func:`fit_ensembles` stacks the fits along a leading axis and steps them together: the same loss
per fit, the same initialisation, the same Adam, and no term couples two fits (a fit's gradient is
its own loss's). Fits with fewer rows are padded with rows of weight zero, which add exact zeros.
The result equals separate :func:`~fourrrr.compensation.residual_mlp.network.fit_ensemble` calls to
rounding (batched kernels sum in another order), not to the byte.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from fourrrr.calibration import EPS_SCALE_RAD
from fourrrr.compensation.residual_mlp.network import (
    MLP_BATCH_ROWS,
    MLPTrainConfig,
    adam_steps,
    decay_terms,
    ensemble_forward,
    fit_ensemble,
    initial_params,
    noise_weights,
    training_torch,
)


def _padded(arrays: list[npt.NDArray[np.float64]], rows: int) -> npt.NDArray[np.float64]:
    """The arrays stacked (G, rows, ...), each zero-filled past its own rows."""
    out = np.zeros((len(arrays), rows, *arrays[0].shape[1:]))
    for g, a in enumerate(arrays):
        out[g, : len(a)] = a
    return out


def fit_ensembles(
    xs: list[npt.NDArray[np.float64]],
    jacs: list[npt.NDArray[np.float64]],
    targets: list[npt.NDArray[np.float64]],
    cfg: MLPTrainConfig,
    priors: list[npt.NDArray[np.float64]],
    *,
    noise: npt.NDArray[np.float64] | None = None,
    pose_weights: list[npt.NDArray[np.float64]],
) -> list[dict[str, Any]]:
    """One structured :func:`~fourrrr.compensation.residual_mlp.network.fit_ensemble` per fit g
    (x (m_g, n, F), jac (m_g, 3, n), target (m_g, 3) [mm, mm, rad], prior (n, F), pose weights (m_g,)),
    all with ``cfg`` and ``noise``, stepped together; returns each fit's parameters (prior included).
    Every fit of at most :data:`MLP_BATCH_ROWS` rows trains full batch; past that, each is fitted
    on its own (its seeded batches are its own)."""
    if not xs:
        return []
    for g, (x, j, t, w) in enumerate(zip(xs, jacs, targets, pose_weights, strict=True)):
        if j.shape != (len(x), 3, x.shape[1]) or t.shape != (len(x), 3) or w.shape != (len(x),):
            raise ValueError(f"fit {g}: x {x.shape}, jac {j.shape}, target {t.shape}, pose weights {w.shape} disagree")
    if max(len(x) for x in xs) > MLP_BATCH_ROWS:
        return [
            fit_ensemble("structured", x, j, t, cfg, p, noise=noise, pose_weights=w)[0]
            for x, j, t, p, w in zip(xs, jacs, targets, priors, pose_weights, strict=True)
        ]
    with training_torch() as torch:
        torch.manual_seed(cfg.seed)
        n_fits, rows = len(xs), max(len(x) for x in xs)
        one = initial_params("structured", cfg.ensemble, xs[0].shape[-1], cfg.hidden, cfg.seed, xs[0].shape[1])
        params = {k: v[None].repeat(n_fits, *([1] * v.dim())) for k, v in one.items()}  # every fit starts alike
        for p in params.values():
            p.requires_grad_(True)
        w = torch.tensor(noise_weights() if noise is None else 1.0 / np.asarray(noise, dtype=np.float64))
        xt = torch.tensor(_padded(xs, rows))  # (G, m, n, F)
        rt = torch.tensor(_padded(targets, rows)) * w  # (G, m, 3)
        pw = torch.tensor(_padded(pose_weights, rows))  # (G, m): zero on the padding
        jt = torch.tensor(_padded(jacs, rows)) * w[None, None, :, None] * EPS_SCALE_RAD  # (G, m, 3, n)
        per_fit = torch.tensor([3.0 * len(x) for x in xs], dtype=torch.float64)  # each fit's own mean
        every = {**params, "prior": torch.tensor(np.stack(priors))}
        decayed = decay_terms(params)

        def step_loss():
            pred = torch.einsum("gnic,genc->geni", jt, ensemble_forward("structured", every, xt))
            data = (((pred - rt[:, None]) ** 2) * pw[:, None, :, None]).sum(dim=(1, 2, 3)) / per_fit
            reg = sum((p**2).sum(dim=tuple(range(1, p.dim()))) for p in decayed)
            # the fits' losses summed: no term couples two fits, so each one's gradient is its own
            return (data + cfg.weight_decay * reg / cfg.ensemble).sum(), data

        adam_steps(params, step_loss, cfg, f"train {n_fits} folds")
        fitted = {**{k: p.detach() for k, p in params.items()}, "prior": every["prior"]}
        return [{k: v[g].clone().contiguous() for k, v in fitted.items()} for g in range(n_fits)]
