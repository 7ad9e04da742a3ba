"""The observation and reward of ``FourRRR-v0``, defined once for the env and the policy.

The env (``fourrrr_env``) builds its observations and rewards with these functions, and the policy
compensator (:class:`fourrrr.rl.policy.RLCompensator`) rebuilds the same observations when it
commands, so a trained policy sees at deployment exactly what it saw in training. A change to the
normalisation is a new :data:`OBS_NORMALISATION_VERSION` (policy files trained with another one
are refused).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from fourrrr.model.geometry import L3_MM, N_CHAINS, Geometry
from fourrrr.model.kinematics import inverse

__all__ = [
    "ALPHA_HOME_RAD",
    "ALPHA_OBS_SCALE_RAD",
    "EPISODE_LENGTH",
    "HOME_POSE",
    "MAX_PHI_HALF_RANGE_DEG",
    "MAX_WORKSPACE_HALF_WIDTH_MM",
    "OBS_NAMES",
    "OBS_NORMALISATION_VERSION",
    "OBS_OFFSET",
    "OBS_SCALE",
    "ORIENTATION_WEIGHT_MM_PER_RAD",
    "PHI_OBS_SCALE_RAD",
    "POSITION_OBS_SCALE_MM",
    "REWARD_SHAPES",
    "WORKSPACE_HALF_WIDTH_MM",
    "normalise_observation",
    "pose_error",
    "reward_error",
    "reward_of_error",
]

# --- the task's extent ----------------------------------------------------------------------------
WORKSPACE_HALF_WIDTH_MM = 60.0  # default target square: the calibration plan's 120 mm square [mm]
MAX_WORKSPACE_HALF_WIDTH_MM = 80.0  # SPEC §1 study workspace, the 160 mm square; the observation's x, y unit [mm]
MAX_PHI_HALF_RANGE_DEG = 10.0  # largest target orientation range; the observation's phi unit [deg]
EPISODE_LENGTH = 50  # default number of targets (steps) per episode [-]
HOME_POSE = np.zeros(3)  # [mm, mm, rad]

# --- observation normalisation (fixed, independent of the env's options) ----------------------------
#: Version of :func:`normalise_observation`; a policy file trained with another one is refused.
OBS_NORMALISATION_VERSION = 1
POSITION_OBS_SCALE_MM = MAX_WORKSPACE_HALF_WIDTH_MM  # x, y slots: x / 80 mm [mm]
PHI_OBS_SCALE_RAD = math.radians(MAX_PHI_HALF_RANGE_DEG)  # phi slots: phi / 10° [rad]
ALPHA_OBS_SCALE_RAD = 0.6  # command slots: (alpha - alpha_home) / 0.6 rad; the 160 mm square, ±10°, needs ≤ 0.51 [rad]
#: Nominal home joint angles, mode +1 (SPEC §1: -81.73°, 8.27°, 98.27°, 188.27°) [rad].
ALPHA_HOME_RAD = inverse(Geometry.nominal(), np.zeros(3))

OBS_NAMES: tuple[str, ...] = (
    "target_x",
    "target_y",
    "target_phi",
    "prev_target_x",
    "prev_target_y",
    "prev_target_phi",
    "base_cmd_1",
    "base_cmd_2",
    "base_cmd_3",
    "base_cmd_4",
)
OBS_SCALE = np.array(
    [POSITION_OBS_SCALE_MM, POSITION_OBS_SCALE_MM, PHI_OBS_SCALE_RAD] * 2 + [ALPHA_OBS_SCALE_RAD] * N_CHAINS
)
OBS_OFFSET = np.concatenate([np.zeros(6), ALPHA_HOME_RAD])


def normalise_observation(
    target: npt.ArrayLike, previous: npt.ArrayLike, base_cmd: npt.ArrayLike
) -> npt.NDArray[np.float32]:
    """The observation of moves to ``target`` (..., 3) [mm, mm, rad] from ``previous`` (..., 3)
    commanded by the base at ``base_cmd`` (..., 4) [rad]: shape (..., 10), float32, in [-1, 1]."""
    raw = np.concatenate(
        [
            np.asarray(target, dtype=np.float64),
            np.asarray(previous, dtype=np.float64),
            np.asarray(base_cmd, dtype=np.float64),
        ],
        axis=-1,
    )
    return np.clip((raw - OBS_OFFSET) / OBS_SCALE, -1.0, 1.0).astype(np.float32)


# --- reward -------------------------------------------------------------------------------------------
ORIENTATION_WEIGHT_MM_PER_RAD = L3_MM  # phi error counts as its arc on the platform circle, L3 = 112 [mm/rad]
REWARD_SHAPES = ("linear", "squared", "quadratic")


def pose_error(pose: npt.ArrayLike, target: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """pose - target (..., 3) [mm, mm, rad], phi wrapped to (-pi, pi]."""
    e = np.asarray(pose, dtype=np.float64) - np.asarray(target, dtype=np.float64)
    e[..., 2] = (e[..., 2] + math.pi) % (2 * math.pi) - math.pi
    return e


def reward_error(
    measured_pose: npt.ArrayLike, target_pose: npt.ArrayLike, reward_scale_mm: float
) -> npt.NDArray[np.float64]:
    """The pose error the reward is a norm of: ``(δx, δy, 112 mm/rad · δφ) / reward_scale_mm``,
    shape (..., 3) [-], δ = measured - target (φ wrapped), both (..., 3) [mm, mm, rad]."""
    err = pose_error(measured_pose, target_pose)
    return err * np.array([1.0, 1.0, ORIENTATION_WEIGHT_MM_PER_RAD]) / reward_scale_mm


def reward_of_error(e: npt.NDArray[np.float64], reward_shape: str) -> npt.NDArray[np.float64]:
    """The reward (...) of a :func:`reward_error` ``e`` (..., 3) [-], before any preload penalty:
    ``-(|e_xy| + |e_φ|)`` ("linear"), minus its square ("squared") or ``-|e|²`` ("quadratic")."""
    if reward_shape == "quadratic":
        return -np.sum(e * e, axis=-1)
    reward = -(np.hypot(e[..., 0], e[..., 1]) + np.abs(e[..., 2]))
    if reward_shape == "squared":
        reward = -reward * reward
    return reward
