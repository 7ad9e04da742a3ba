"""Training a residual model on top of a calibrated geometric model (both variants)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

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
from fourrrr.model.kinematics import alpha_columns, as_batch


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

    geometric_model: the result of ``calibrate(..., "geometric")`` (ours), of any robot
    (``geometric_model.robot``, n chains); alpha_cmd (m, n) [rad] the commands sent; measured (m, 3)
    [mm, mm, rad] the tracker's poses.
    """
    cfg = config or TrainConfig()
    if cfg.variant not in VARIANTS:
        raise InputError(f"variant must be one of {', '.join(VARIANTS)}, got {cfg.variant!r}")
    a, _ = as_batch(alpha_cmd, geometric_model.n_chains, "alpha_cmd", columns=alpha_columns(geometric_model.n_chains))
    meas, _ = as_batch(measured, 3, "measured")
    if a.shape[0] != meas.shape[0]:
        raise InputError(f"measured: {meas.shape[0]} rows, alpha_cmd has {a.shape[0]}")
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
