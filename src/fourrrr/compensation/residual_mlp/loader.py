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
from fourrrr.compensation.residual_mlp.features import (
    JOINT_FEATURES,
    DirectedFeatures,
    FourierFeatures,
    JointFeatures,
    PeriodicFeatures,
)
from fourrrr.compensation.residual_mlp.network import expected_shapes, torch_module
from fourrrr.compensation.residual_mlp.schema import KIND
from fourrrr.errors import InputError, ModelFileError
from fourrrr.io.model_file import read_sidecar
from fourrrr.model.geometry import Geometry
from fourrrr.model.joint_basis import DIRECTION_KEY, DIRECTION_TEXT


def _features(payload: dict, path: Path, n_chains: int) -> tuple[JointFeatures | None, int]:
    """The joint features of a structured model (None for the pose variant, whose features kind is
    checked already) and the network's input width."""
    f = payload["features"]
    if payload["variant"] != "structured":
        if DIRECTION_KEY in f:
            raise ModelFileError(f"{path}: residual-mlp: a pose-variant model has no {DIRECTION_KEY}")
        return None, 3  # pose inputs (x, y, r phi)
    if DIRECTION_KEY in f:  # the backlash column after the angle basis
        if f[DIRECTION_KEY] != DIRECTION_TEXT:
            raise ModelFileError(f"{path}: residual-mlp features: {DIRECTION_KEY} must read {DIRECTION_TEXT!r}")
        base, width = _angle_features({k: v for k, v in f.items() if k != DIRECTION_KEY}, path, n_chains)
        return DirectedFeatures(base), width + 1
    return _angle_features(f, path, n_chains)


def _angle_features(f: dict, path: Path, n_chains: int) -> tuple[FourierFeatures | PeriodicFeatures, int]:
    """A structured model's basis of the joint angle and its width."""
    if f["kind"] == "fourier-periodic":
        if "harmonics" not in f or "period_rad" not in f:
            raise ModelFileError(f"{path}: residual-mlp periodic features lack harmonics or period_rad")
        try:
            periodic = JOINT_FEATURES["fourier-periodic"].from_dict(f)
        except InputError as e:
            raise ModelFileError(f"{path}: residual-mlp features: {e}") from None
        return periodic, periodic.width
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
    return features, features.width


def _weights(payload: dict, path: Path, expect: dict[str, list[int]]) -> tuple[dict, Path]:
    """The weights file's tensors (read with ``weights_only``, never unpickled), each of the expected
    name, shape, dtype float64 and finite; and the file's path."""
    torch = torch_module()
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
    return dict(state), wpath


def _domain(payload: dict, path: Path, geometry: Geometry) -> Domain | Support | None:
    """The model's domain (where it is trusted, and its fallback outside), of the model's robot."""
    d = payload["domain"]
    if d is None:
        return None
    domain: Domain | Support
    if d.get("kind") == "support":
        try:
            domain = Support.from_dict(d)
        except (KeyError, TypeError, ValueError, InputError) as exc:
            raise ModelFileError(
                f"{path}: residual-mlp domain: the fallback compensator is malformed ({exc})"
            ) from None
        fallback_robot = domain.fallback_geometry.robot
    else:
        if not all(h >= lo for lo, h in zip(d["lo_mm_mm_rad"], d["hi_mm_mm_rad"], strict=False)):
            raise ModelFileError(f"{path}: residual-mlp domain: every hi must be at least its lo")
        domain = Domain.from_dict(d)
        fallback_robot = domain.fallback.robot
    if fallback_robot != geometry.robot:
        raise ModelFileError(f"{path}: residual-mlp domain: the fallback geometry is of another robot than the model's")
    return domain


def _uncertainty(um: dict, path: Path) -> tuple[list[float] | None, float | None]:
    """The uncertainty model's residual σ per DOF [mm, mm, rad] and joint σ [rad], each >= 0."""
    sigma = um.get("residual_sigma_mm_mm_rad")
    if sigma is not None and any(v < 0 for v in sigma):
        raise ModelFileError(f"{path}: residual-mlp: uncertainty_model.residual_sigma_mm_mm_rad must be >= 0")
    joint_sigma = um.get("joint_sigma_rad")
    if joint_sigma is not None and not (math.isfinite(joint_sigma) and joint_sigma >= 0):
        raise ModelFileError(f"{path}: residual-mlp: uncertainty_model.joint_sigma_rad must be finite and >= 0")
    return sigma, None if joint_sigma is None else float(joint_sigma)


def from_payload(payload: dict, path: str | os.PathLike) -> LearnedCompensator:
    """Loader for ``compensation.KINDS["residual-mlp"]`` (``payload`` already matches
    :data:`PAYLOAD_SCHEMA`): checks the weights' hash, shapes and values."""
    path = Path(path)
    variant = payload["variant"]
    kind = payload["features"]["kind"]
    if (variant == "structured") != (kind in JOINT_FEATURES):
        raise ModelFileError(f"{path}: residual-mlp variant {variant!r} with features of kind {kind!r}")
    geometry = Geometry.from_dict(payload["geometry"])
    n_chains = geometry.n_chains
    features, width = _features(payload, path, n_chains)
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
    state, wpath = _weights(payload, path, expect)
    domain = _domain(payload, path, geometry)
    meta = {k: v for k, v in payload.items() if k in ("training", "training_data_sha256", "uncertainty", "source")}
    cov = state.pop("reid_cov").numpy() if with_cov else None
    if cov is not None and (not np.allclose(cov, cov.T) or np.any(np.diag(cov) < 0)):
        raise ModelFileError(
            f"{path}: residual-mlp: reid_cov in {wpath} is not a covariance (symmetric, diagonal >= 0)"
        )
    sigma, joint_sigma = _uncertainty(um, path)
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
        joint_sigma=joint_sigma,
    )


def load_learned(path: str | os.PathLike) -> LearnedCompensator:
    """Load a residual-mlp model file (``<stem>.json``)."""
    return from_payload(read_model_file(path, KIND)[1], Path(path))
