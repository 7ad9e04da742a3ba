"""Compensators: target poses in, joint commands out; geometric, IDW, residual MLP; the registry."""

from fourrrr.compensation.base import Compensator, predistort
from fourrrr.compensation.calibrate import calibrate
from fourrrr.compensation.geometric import GeometricCompensator
from fourrrr.compensation.idw import IDWCompensator, idw
from fourrrr.compensation.registry import KINDS, METHODS, FitContext, Kind, Method, fit_methods, load
from fourrrr.compensation.residual_mlp import (
    Domain,
    FourierFeatures,
    Hyperparameters,
    LearnedCompensator,
    Reidentification,
    TrainConfig,
    TrainResult,
    dalpha_transfer,
    data_hash,
    expected_shapes,
    from_payload,
    link_angles,
    noise_weights,
    pose_inputs,
    reidentify,
    train,
)
from fourrrr.errors import ModelFileError
from fourrrr.io.model_file import (
    metadata_fields,
    model_files,
    parse_json,
    read_model_file,
    read_sidecar,
    sidecar_name,
    validate,
    write_model_file,
)

__all__ = [
    "Compensator",
    "Domain",
    "calibrate",
    "FitContext",
    "FourierFeatures",
    "GeometricCompensator",
    "Hyperparameters",
    "IDWCompensator",
    "KINDS",
    "Kind",
    "LearnedCompensator",
    "METHODS",
    "Method",
    "ModelFileError",
    "Reidentification",
    "TrainConfig",
    "TrainResult",
    "dalpha_transfer",
    "data_hash",
    "expected_shapes",
    "fit_methods",
    "from_payload",
    "idw",
    "link_angles",
    "load",
    "metadata_fields",
    "model_files",
    "noise_weights",
    "parse_json",
    "pose_inputs",
    "predistort",
    "read_model_file",
    "read_sidecar",
    "reidentify",
    "sidecar_name",
    "train",
    "validate",
    "write_model_file",
]
