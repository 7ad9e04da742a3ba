"""Inputs of the residual MLP: a basis of each chain's joint angle (structured variant:
``model.joint_basis``), the normalised pose (pose variant), and the joint-offset columns that
carry a joint error to the pose."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from fourrrr.model.error_model import transfer_matrix
from fourrrr.model.geometry import Geometry
from fourrrr.model.joint_basis import (
    ANGLE_MARGIN,
    ANGLE_PAD_RAD,
    JOINT_FEATURES,
    DirectedFeatures,
    FourierFeatures,
    JointFeatures,
    PeriodicFeatures,
    approach_direction,
    features_from_dict,
    is_directed,
)
from fourrrr.model.kinematics import chain_state

__all__ = [
    "ANGLE_MARGIN",
    "ANGLE_PAD_RAD",
    "JOINT_FEATURES",
    "DirectedFeatures",
    "FourierFeatures",
    "JointFeatures",
    "PeriodicFeatures",
    "approach_direction",
    "dalpha_transfer",
    "features_from_dict",
    "is_directed",
    "joint_scatter_gain",
    "link_angles",
    "pose_in_scale_mm",
    "pose_inputs",
]


def link_angles(model: Geometry, poses: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """The model's link angles alpha_n at poses (m, 3): shape (m, n) [rad], n chains."""
    return chain_state(model, poses).alpha


def dalpha_transfer(model: Geometry, poses: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Je_W columns of the n joint offsets at poses (m, 3): shape (m, 3, n) [mm/rad, rad/rad]."""
    return transfer_matrix(model, poses, weighted=True)[:, :, model.dalpha_index]


def joint_scatter_gain(model: Geometry, poses: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """The pose scatter per DOF that an independent scatter of 1 rad on every joint leaves at poses
    (m, 3): the row norms of :func:`dalpha_transfer`, shape (m, 3) [mm/rad, mm/rad, rad/rad]."""
    return np.sqrt(np.sum(dalpha_transfer(model, poses) ** 2, axis=2))


def pose_in_scale_mm(model: Geometry) -> float:
    """What the pose variant divides its inputs by: the robot's calibration half width [mm] (60 for the paper's)."""
    return float(model.robot.workspace.calibration_half_width_mm)


def pose_inputs(poses: npt.NDArray[np.float64], model: Geometry) -> npt.NDArray[np.float64]:
    """Normalised pose inputs of the pose variant: (x, y, r phi) / :func:`pose_in_scale_mm`, shape (m, 3),
    r the robot's ``orientation_arc_mm_per_rad``."""
    arc = model.orientation_arc_mm_per_rad
    return np.column_stack([poses[:, 0], poses[:, 1], poses[:, 2] * arc]) / pose_in_scale_mm(model)
