"""Training a residual model on top of a calibrated geometric model (both variants)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from fourrrr.calibration import Reidentification, reidentify
from fourrrr.compensation.residual_mlp.compensator import LearnedCompensator
from fourrrr.compensation.residual_mlp.domain import Domain
from fourrrr.compensation.residual_mlp.features import FourierFeatures, dalpha_transfer, link_angles, pose_inputs
from fourrrr.compensation.residual_mlp.network import TrainConfig, data_hash, fit_ensemble
from fourrrr.compensation.residual_mlp.schema import VARIANTS
from fourrrr.determinism import single_threaded
from fourrrr.errors import InputError
from fourrrr.model import forward
from fourrrr.model.geometry import Geometry


@dataclass
class TrainResult:
    compensator: LearnedCompensator
    loss: float
    reid: Reidentification | None = None
    info: dict = field(default_factory=dict)


@single_threaded
def train(
    geometric_model: Geometry, alpha_cmd: npt.ArrayLike, measured: npt.ArrayLike, config: TrainConfig | None = None
) -> TrainResult:
    """Train a residual model on top of a calibrated geometric model.

    geometric_model: the result of ``calibrate(..., "geometric")`` (ours); alpha_cmd (n, 4) [rad]
    the commands sent; measured (n, 3) [mm, mm, rad] the tracker's poses.
    """
    cfg = config or TrainConfig()
    if cfg.variant not in VARIANTS:
        raise InputError(f"variant must be one of {', '.join(VARIANTS)}, got {cfg.variant!r}")
    a = np.asarray(alpha_cmd, dtype=np.float64)
    meas = np.asarray(measured, dtype=np.float64)
    meta: dict[str, Any] = {
        "training": {**cfg.to_dict(), "n_poses": int(a.shape[0])},
        "training_data_sha256": data_hash(a, meas),
    }
    reid = None
    if cfg.variant == "structured":
        feats = FourierFeatures.from_angles(a + geometric_model.dalpha[None, :], cfg.harmonics)
        reid = reidentify(geometric_model, a, meas, feats)
        model = reid.geometry
        pred = forward(model, a, initial=meas)
        x = feats(link_angles(model, pred))
        params, loss = fit_ensemble("structured", x, dalpha_transfer(model, pred), meas - pred, cfg, reid.coef)
        meta["training"]["reidentification"] = {"iterations": reid.iterations, "fit_rms": reid.fit_rms}
    else:
        feats = None
        model = geometric_model
        pred = forward(model, a, initial=meas)
        params, loss = fit_ensemble("pose", pose_inputs(pred, model), None, meas - pred, cfg)
    meta["training"]["final_loss"] = loss
    comp = LearnedCompensator(model, cfg.variant, params, feats, meta, domain=Domain.from_poses(meas, geometric_model))
    return TrainResult(comp, loss, reid)
