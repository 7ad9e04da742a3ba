"""Loading a residual-mlp model file: payload checks, the weights' hash, shapes and values."""

from __future__ import annotations

import io
import math
import os
import warnings
from pathlib import Path

import numpy as np

from fourrrr.compensation.model_files import read_model_file
from fourrrr.compensation.residual_mlp.compensator import LearnedCompensator
from fourrrr.compensation.residual_mlp.domain import Domain, Support
from fourrrr.compensation.residual_mlp.features import JOINT_FEATURES, FourierFeatures, JointFeatures
from fourrrr.compensation.residual_mlp.network import expected_shapes, torch_module
from fourrrr.compensation.residual_mlp.schema import KIND
from fourrrr.errors import InputError, ModelFileError
from fourrrr.io.model_file import read_sidecar
from fourrrr.model.geometry import Geometry


def from_payload(payload: dict, path: str | os.PathLike) -> LearnedCompensator:
    """Loader for ``compensation.KINDS["residual-mlp"]`` (``payload`` already matches
    :data:`PAYLOAD_SCHEMA`): checks the weights' hash, shapes and values."""
    torch = torch_module()
    path = Path(path)
    variant = payload["variant"]
    if (variant == "structured") != (payload["features"]["kind"] in JOINT_FEATURES):
        raise ModelFileError(
            f"{path}: residual-mlp variant {variant!r} with features of kind {payload['features']['kind']!r}"
        )
    geometry = Geometry.from_dict(payload["geometry"])
    n_chains = geometry.n_chains
    features: JointFeatures | None = None
    width = 3  # pose inputs (x, y, r phi)
    if variant == "structured" and payload["features"]["kind"] == "fourier-periodic":
        f = payload["features"]
        if "harmonics" not in f or "period_rad" not in f:
            raise ModelFileError(f"{path}: residual-mlp periodic features lack harmonics or period_rad")
        try:
            features = JOINT_FEATURES["fourier-periodic"].from_dict(f)
        except InputError as e:
            raise ModelFileError(f"{path}: residual-mlp features: {e}") from None
        width = features.width
    elif variant == "structured":
        f = payload["features"]
        if "harmonics" not in f or "lo_rad" not in f or "hi_rad" not in f:
            raise ModelFileError(f"{path}: residual-mlp features lack harmonics, lo_rad or hi_rad")
        features = FourierFeatures.from_dict(f)
        if len(features.lo) != n_chains or len(features.hi) != n_chains:
            raise ModelFileError(
                f"{path}: residual-mlp features: lo_rad and hi_rad need one value per chain of its robot "
                f"({n_chains}), got {len(features.lo)} and {len(features.hi)}"
            )
        if not all(h > lo for lo, h in zip(features.lo, features.hi, strict=False)):
            raise ModelFileError(f"{path}: residual-mlp features: every hi_rad must exceed its lo_rad")
        width = features.width
    arch = payload["architecture"]
    expect = expected_shapes(variant, arch["members"], arch["hidden"], width, n_chains)
    if arch["shapes"] != expect:
        raise ModelFileError(
            f"{path}: residual-mlp architecture shapes {arch['shapes']} do not fit "
            f"{arch['members']} members of {arch['hidden']} hidden units on {width} inputs"
            + (f" for {n_chains} chains" if variant == "structured" else "")
        )
    um = payload.get("uncertainty_model") or {}
    with_cov = um.get("covariance") is not None
    if with_cov:
        if variant != "structured":
            raise ModelFileError(f"{path}: residual-mlp: a parameter covariance belongs to the structured variant only")
        n_theta = 7 * n_chains + n_chains * width
        expect = {**expect, "reid_cov": [n_theta, n_theta]}
    wpath, data = read_sidecar(path, "weights_file", payload["weights_file"], payload["weights_sha256"], "weights")
    try:
        with warnings.catch_warnings():  # torch warns about odd pickle protocols before refusing them
            warnings.simplefilter("ignore")
            state = torch.load(io.BytesIO(data), weights_only=True)
    except Exception:  # noqa: BLE001 - any unpickling failure is a bad file
        raise ModelFileError(
            f"{path}: weights file {wpath} is not a plain tensor file (refused without unpickling anything)"
        ) from None
    if (
        not isinstance(state, dict)
        or set(state) != set(expect)
        or any(
            not isinstance(state[k], torch.Tensor)
            or list(state[k].shape) != expect[k]
            or state[k].dtype != torch.float64
            or not bool(torch.isfinite(state[k]).all())
            for k in expect
        )
    ):
        raise ModelFileError(
            f"{path}: weights in {wpath} do not match the architecture in the metadata (names, shapes, float64, finite)"
        )
    domain: Domain | Support | None = None
    if payload["domain"] is not None and payload["domain"].get("kind") == "support":
        d = payload["domain"]
        try:
            domain = Support.from_dict(d)
        except (KeyError, TypeError, ValueError, InputError) as exc:
            raise ModelFileError(
                f"{path}: residual-mlp domain: the fallback compensator is malformed ({exc})"
            ) from None
        if domain.fallback_geometry.robot != geometry.robot:
            raise ModelFileError(
                f"{path}: residual-mlp domain: the fallback geometry is of another robot than the model's"
            )
    elif payload["domain"] is not None:
        d = payload["domain"]
        if not all(h >= lo for lo, h in zip(d["lo_mm_mm_rad"], d["hi_mm_mm_rad"], strict=False)):
            raise ModelFileError(f"{path}: residual-mlp domain: every hi must be at least its lo")
        domain = Domain.from_dict(d)
        if domain.fallback.robot != geometry.robot:
            raise ModelFileError(
                f"{path}: residual-mlp domain: the fallback geometry is of another robot than the model's"
            )
    meta = {k: v for k, v in payload.items() if k in ("training", "training_data_sha256", "uncertainty", "source")}
    state = dict(state)
    cov = state.pop("reid_cov").numpy() if with_cov else None
    if cov is not None and (not np.allclose(cov, cov.T) or np.any(np.diag(cov) < 0)):
        raise ModelFileError(
            f"{path}: residual-mlp: reid_cov in {wpath} is not a covariance (symmetric, diagonal >= 0)"
        )
    sigma = um.get("residual_sigma_mm_mm_rad")
    if sigma is not None and any(v < 0 for v in sigma):
        raise ModelFileError(f"{path}: residual-mlp: uncertainty_model.residual_sigma_mm_mm_rad must be >= 0")
    joint_sigma = um.get("joint_sigma_rad")
    if joint_sigma is not None and not (math.isfinite(joint_sigma) and joint_sigma >= 0):
        raise ModelFileError(f"{path}: residual-mlp: uncertainty_model.joint_sigma_rad must be finite and >= 0")
    return LearnedCompensator(
        geometry,
        variant,
        state,
        features,
        meta,
        mode=payload["mode"],
        domain=domain,
        covariance=cov,
        residual_sigma=sigma,
        joint_sigma=None if joint_sigma is None else float(joint_sigma),
    )


def load_learned(path: str | os.PathLike) -> LearnedCompensator:
    """Load a residual-mlp model file (``<stem>.json``)."""
    return from_payload(read_model_file(path, KIND)[1], Path(path))
