"""Compensators: target poses in, joint commands out; geometric, IDW, residual MLP."""

from fourrrr.compensation.base import Compensator, GeometricCompensator, IDWCompensator, Kind, ModelFileError, idw, load, metadata_fields, model_files, parse_json, predistort, read_model_file, read_sidecar, sidecar_name, validate, write_model_file
from fourrrr.compensation.residual_mlp import Domain, FourierFeatures, Hyperparameters, LearnedCompensator, Reidentification, TrainConfig, TrainResult, dalpha_transfer, data_hash, expected_shapes, from_payload, link_angles, load, noise_weights, pose_inputs, reidentify, train

__all__ = ['Compensator', 'Domain', 'FourierFeatures', 'GeometricCompensator', 'Hyperparameters', 'IDWCompensator', 'Kind', 'LearnedCompensator', 'ModelFileError', 'Reidentification', 'TrainConfig', 'TrainResult', 'dalpha_transfer', 'data_hash', 'expected_shapes', 'from_payload', 'idw', 'link_angles', 'load', 'load', 'metadata_fields', 'model_files', 'noise_weights', 'parse_json', 'pose_inputs', 'predistort', 'read_model_file', 'read_sidecar', 'reidentify', 'sidecar_name', 'train', 'validate', 'write_model_file']
