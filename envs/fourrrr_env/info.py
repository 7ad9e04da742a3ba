"""The ``info`` dict of a ``FourRRR-v0`` / ``PlanarRRR-v0`` step (see the env's Info section)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from fourrrr.measure import pose_from_points
from fourrrr.model import Geometry
from fourrrr.model.nullspace import internal_force_bases, internal_force_basis, internal_force_direction
from fourrrr.rl.spaces import pose_error

FloatArray = npt.NDArray[np.float64]


def _error_entries(prefix: str, err: FloatArray) -> dict[str, float]:
    """x, y, |xy| [mm] and phi [deg] entries of a pose error (3,) [mm, mm, rad]."""
    return {
        f"{prefix}_error_x_mm": float(err[0]),
        f"{prefix}_error_y_mm": float(err[1]),
        f"{prefix}_error_mm": float(math.hypot(err[0], err[1])),
        f"{prefix}_error_phi_deg": float(math.degrees(err[2])),
    }


def preload_torque(model_geometry: Geometry, pose: FloatArray, torques: FloatArray) -> float:
    """The internal-force (preload) torque of servo ``torques`` (n,) [N·m] at ``pose`` (3,): for n = 4
    the signed component along the unit null vector of Jᵀ (``internal_force_direction``), for n > 4
    the norm of its projection on that null space, 0 for a 3RRR (no internal force) [N·m]."""
    n = model_geometry.n_chains
    if n == 4:
        return float(internal_force_direction(model_geometry, pose) @ torques)
    if n == 3:
        return 0.0
    return float(np.linalg.norm(internal_force_basis(model_geometry, pose).T @ torques))


def step_info(
    *,
    step: int,
    target: FloatArray,
    previous: FloatArray,
    base_cmd: FloatArray,
    correction: FloatArray,
    cmd: FloatArray,
    m1: Any,
    m2: Any,
    true_pose: FloatArray | None,
    torques: FloatArray | None,
    model_geometry: Geometry,
    robot_seed: int,
    orientation_weight_mm_per_rad: float,
    preload_pose: FloatArray | None = None,
) -> dict[str, Any]:
    """The info of a move to ``target`` (3,) from ``previous`` (3,) [mm, mm, rad] at ``cmd`` (n,) [rad],
    measured at ``m1``, ``m2`` (2,) [mm]; ``true_pose`` (3,) and ``torques`` (n,) [N·m] when the cell
    tells them (else NaN entries). The preload is :func:`preload_torque` of the controller's model
    at the measured pose (at ``preload_pose`` (3,), base frame, when the poses are an instrument's);
    ``weighted_error_mm`` weighs phi by ``orientation_weight_mm_per_rad``."""
    m1 = np.array(m1, dtype=np.float64).reshape(2)
    m2 = np.array(m2, dtype=np.float64).reshape(2)
    measured = pose_from_points(m1, m2)
    err = pose_error(measured, target)
    true_err = np.full(3, np.nan) if true_pose is None else pose_error(true_pose, target)
    if torques is None:
        torques, preload = np.full(model_geometry.n_chains, np.nan), math.nan
    else:
        preload = preload_torque(model_geometry, measured if preload_pose is None else preload_pose, torques)
    return {
        "step": step,
        "target_pose": np.array(target, dtype=np.float64),
        "previous_target_pose": np.array(previous, dtype=np.float64),
        "base_cmd_rad": np.array(base_cmd, dtype=np.float64),
        "correction_rad": np.array(correction, dtype=np.float64),
        "alpha_cmd_rad": cmd,
        "m1_mm": m1,
        "m2_mm": m2,
        "measured_pose": measured.copy(),
        **_error_entries("measured", err),
        "weighted_error_mm": float(math.hypot(err[0], err[1]) + orientation_weight_mm_per_rad * abs(err[2])),
        "true_pose": np.full(3, np.nan) if true_pose is None else true_pose.copy(),
        **_error_entries("true", true_err),
        "servo_torques_Nm": torques,
        "preload_torque_Nm": preload,
        "robot_seed": robot_seed,
    }


def _error_arrays(prefix: str, err: FloatArray) -> dict[str, FloatArray]:
    """:func:`_error_entries` of k pose errors (k, 3), each entry (k,)."""
    return {
        f"{prefix}_error_x_mm": err[:, 0].copy(),
        f"{prefix}_error_y_mm": err[:, 1].copy(),
        f"{prefix}_error_mm": np.hypot(err[:, 0], err[:, 1]),
        f"{prefix}_error_phi_deg": np.degrees(err[:, 2]),
    }


def step_infos(
    *,
    step: npt.NDArray[np.int64],
    target: FloatArray,
    previous: FloatArray,
    base_cmd: FloatArray,
    correction: FloatArray,
    cmd: FloatArray,
    m1: FloatArray,
    m2: FloatArray,
    true_pose: FloatArray,
    torques_Nm: FloatArray,
    model_geometry: Geometry,
    robot_seed: npt.NDArray[np.int64],
    orientation_weight_mm_per_rad: float,
) -> dict[str, npt.NDArray[Any]]:
    """:func:`step_info` of k moves at once, each entry's array with a leading axis of k: ``step``,
    ``robot_seed`` (k,) ints; poses (k, 3) [mm, mm, rad]; commands (k, n) [rad]; points (k, 2) [mm];
    torques (k, n) [N·m]. The same numbers as k calls of :func:`step_info`, to rounding."""
    measured = pose_from_points(m1, m2).reshape(-1, 3)
    err = pose_error(measured, target)
    true_err = pose_error(true_pose, target)
    basis = internal_force_bases(model_geometry, measured)  # (k, n, n - 3)
    along = np.einsum("knj,kn->kj", basis, torques_Nm)
    if model_geometry.n_chains == 4:
        preload = along[:, 0]
    else:
        preload = np.linalg.norm(along, axis=1)
    return {
        "step": np.asarray(step, dtype=np.int64).copy(),
        "target_pose": np.array(target, dtype=np.float64),
        "previous_target_pose": np.array(previous, dtype=np.float64),
        "base_cmd_rad": np.array(base_cmd, dtype=np.float64),
        "correction_rad": np.array(correction, dtype=np.float64),
        "alpha_cmd_rad": np.array(cmd, dtype=np.float64),
        "m1_mm": np.array(m1, dtype=np.float64),
        "m2_mm": np.array(m2, dtype=np.float64),
        "measured_pose": measured,
        **_error_arrays("measured", err),
        "weighted_error_mm": np.hypot(err[:, 0], err[:, 1]) + orientation_weight_mm_per_rad * np.abs(err[:, 2]),
        "true_pose": np.array(true_pose, dtype=np.float64),
        **_error_arrays("true", true_err),
        "servo_torques_Nm": np.array(torques_Nm, dtype=np.float64),
        "preload_torque_Nm": preload,
        "robot_seed": np.asarray(robot_seed, dtype=np.int64).copy(),
    }
