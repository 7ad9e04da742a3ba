"""The observation and reward of the envs (``FourRRR-v0``, ``PlanarRRR-v0``), defined once for the env
and the policy, for a robot of any number of chains n.

The env (``fourrrr_env``) builds its observations and rewards with :func:`spaces_of` of its robot,
and the policy compensator (:class:`fourrrr.rl.policy.RLCompensator`) rebuilds the same
observations when it commands, so a trained policy sees at deployment exactly what it saw in
training. The observation has 6 + n slots (target, previous target, the base's n commands), the
action n. The normalisation takes its units from the robot's description: x, y by the study
square's half width, phi by its orientation half range, each command about the robot's nominal
home angle; for the paper's robot these are 80 mm, 10° and SPEC §1's home angles, as they always
were. A change to the normalisation is a new :data:`OBS_NORMALISATION_VERSION` (policy files
trained with another one are refused).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from fourrrr.model.description import DEFAULT_ROBOT, RobotDescription, expect_robot

__all__ = [
    "ALPHA_OBS_SCALE_RAD",
    "EPISODE_LENGTH",
    "HOME_POSE",
    "OBS_NORMALISATION_VERSION",
    "POSE_OBS_SLOTS",
    "REWARD_SHAPES",
    "RobotSpaces",
    "WORKSPACE_HALF_WIDTH_MM",
    "normalise_observation",
    "obs_names",
    "pose_error",
    "reward_error",
    "reward_of_error",
    "spaces_of",
    "FEEDBACK_SLOTS",
    "OBSERVED_ERROR_SCALE_MM",
    "feedback_slots",
]

EPISODE_LENGTH = 50  # default number of targets (steps) per episode [-]
HOME_POSE = np.zeros(3)  # [mm, mm, rad]

#: Version of the observation normalisation; a policy file trained with another one is refused.
OBS_NORMALISATION_VERSION = 1
POSE_OBS_SLOTS = 6  # target (x, y, phi) and previous target (x, y, phi) [-]
ALPHA_OBS_SCALE_RAD = (
    0.6  # command slots: (alpha - alpha_home) / 0.6 rad; the paper's 160 mm square, ±10°, needs ≤ 0.51 [rad]
)
REWARD_SHAPES = ("linear", "squared", "quadratic")
FEEDBACK_SLOTS = 3  # observe_error's slots after the 6 + n: the last measured (δx, δy, r δφ) [-]
OBSERVED_ERROR_SCALE_MM = 0.1  # those slots' value 1: the paper's calibrated level (clipped to ±1) [mm]


def feedback_slots(last_error_mm: npt.ArrayLike) -> npt.NDArray[np.float32]:
    """The observed last measured error (..., 3) (δx [mm], δy [mm], r δφ [mm]) as observation slots
    (..., 3), float32, clipped to [-1, 1]."""
    return np.clip(np.asarray(last_error_mm, dtype=np.float64) / OBSERVED_ERROR_SCALE_MM, -1.0, 1.0).astype(np.float32)


def obs_names(n_chains: int) -> tuple[str, ...]:
    """Names of the 6 + n observation slots of a robot of ``n_chains`` chains."""
    pose = ("target_x", "target_y", "target_phi", "prev_target_x", "prev_target_y", "prev_target_phi")
    return pose + tuple(f"base_cmd_{i + 1}" for i in range(n_chains))


@dataclass(frozen=True, eq=False)
class RobotSpaces:
    """The observation normalisation and the reward weighting of one robot (:func:`spaces_of`).

    ``max_workspace_half_width_mm``: the robot's study square half width, the x, y unit and the
    largest target square [mm]; ``max_phi_half_range_deg``: its orientation half range, the phi
    unit and the largest target range [deg]; ``workspace_half_width_mm``: the default target
    square, the calibration square [mm]; ``alpha_home_rad`` (n,): the nominal home angles the
    command slots are centred on [rad]; ``orientation_weight_mm_per_rad``: a phi error counts as
    its arc on the robot's mean platform radius [mm/rad]; ``obs_scale``, ``obs_offset`` (6 + n,).
    """

    robot: RobotDescription
    n_chains: int
    obs_names: tuple[str, ...]
    max_workspace_half_width_mm: float
    max_phi_half_range_deg: float
    workspace_half_width_mm: float
    alpha_home_rad: npt.NDArray[np.float64]
    orientation_weight_mm_per_rad: float
    obs_scale: npt.NDArray[np.float64]
    obs_offset: npt.NDArray[np.float64]

    @property
    def obs_size(self) -> int:
        return len(self.obs_names)

    def normalise(
        self, target: npt.ArrayLike, previous: npt.ArrayLike, base_cmd: npt.ArrayLike
    ) -> npt.NDArray[np.float32]:
        """The observation of moves to ``target`` (..., 3) [mm, mm, rad] from ``previous`` (..., 3)
        commanded by the base at ``base_cmd`` (..., n) [rad]: shape (..., 6 + n), float32, in [-1, 1]."""
        raw = np.concatenate(
            [
                np.asarray(target, dtype=np.float64),
                np.asarray(previous, dtype=np.float64),
                np.asarray(base_cmd, dtype=np.float64),
            ],
            axis=-1,
        )
        return np.clip((raw - self.obs_offset) / self.obs_scale, -1.0, 1.0).astype(np.float32)

    def reward_error(
        self, measured_pose: npt.ArrayLike, target_pose: npt.ArrayLike, reward_scale_mm: float
    ) -> npt.NDArray[np.float64]:
        """The pose error the reward is a norm of: ``(δx, δy, w · δφ) / reward_scale_mm``, shape
        (..., 3) [-], δ = measured - target (φ wrapped), both (..., 3) [mm, mm, rad], w the
        orientation weight (112 mm/rad for the paper's robot)."""
        err = pose_error(measured_pose, target_pose)
        return err * np.array([1.0, 1.0, self.orientation_weight_mm_per_rad]) / reward_scale_mm


@functools.lru_cache(maxsize=16)
def _spaces(robot: RobotDescription) -> RobotSpaces:
    ws = robot.workspace
    home = np.array(robot.home_alpha(), dtype=np.float64)
    home.setflags(write=False)
    phi_unit_rad = math.radians(ws.phi_half_range_deg)
    n = robot.n_chains
    scale = np.array([ws.half_width_mm, ws.half_width_mm, phi_unit_rad] * 2 + [ALPHA_OBS_SCALE_RAD] * n)
    offset = np.concatenate([np.zeros(POSE_OBS_SLOTS), home])
    for a in (scale, offset):
        a.setflags(write=False)
    return RobotSpaces(
        robot=robot,
        n_chains=n,
        obs_names=obs_names(n),
        max_workspace_half_width_mm=float(ws.half_width_mm),
        max_phi_half_range_deg=float(ws.phi_half_range_deg),
        workspace_half_width_mm=float(ws.calibration_half_width_mm),
        alpha_home_rad=home,
        orientation_weight_mm_per_rad=float(robot.orientation_arc_mm_per_rad),
        obs_scale=scale,
        obs_offset=offset,
    )


def spaces_of(robot: RobotDescription = DEFAULT_ROBOT) -> RobotSpaces:
    """The :class:`RobotSpaces` of ``robot`` (default the paper's robot). Cached per robot (by its
    numbers' SHA-256)."""
    return _spaces(expect_robot(robot, "spaces_of"))


#: The paper robot's default target square (its calibration square's half width) [mm].
WORKSPACE_HALF_WIDTH_MM = spaces_of().workspace_half_width_mm


def normalise_observation(
    target: npt.ArrayLike,
    previous: npt.ArrayLike,
    base_cmd: npt.ArrayLike,
    robot: RobotDescription = DEFAULT_ROBOT,
) -> npt.NDArray[np.float32]:
    """:meth:`RobotSpaces.normalise` of ``robot`` (default the paper's robot): (..., 6 + n) float32."""
    return spaces_of(robot).normalise(target, previous, base_cmd)


def reward_error(
    measured_pose: npt.ArrayLike,
    target_pose: npt.ArrayLike,
    reward_scale_mm: float,
    robot: RobotDescription = DEFAULT_ROBOT,
) -> npt.NDArray[np.float64]:
    """:meth:`RobotSpaces.reward_error` of ``robot`` (default the paper's robot): (..., 3) [-]."""
    return spaces_of(robot).reward_error(measured_pose, target_pose, reward_scale_mm)


# --- reward -------------------------------------------------------------------------------------------


def pose_error(pose: npt.ArrayLike, target: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """pose - target (..., 3) [mm, mm, rad], phi wrapped to (-pi, pi]."""
    e = np.asarray(pose, dtype=np.float64) - np.asarray(target, dtype=np.float64)
    e[..., 2] = (e[..., 2] + math.pi) % (2 * math.pi) - math.pi
    return e


def reward_of_error(e: npt.NDArray[np.float64], reward_shape: str) -> npt.NDArray[np.float64]:
    """The reward (...) of a :meth:`RobotSpaces.reward_error` ``e`` (..., 3) [-], before any preload
    penalty: ``-(|e_xy| + |e_φ|)`` ("linear"), minus its square ("squared") or ``-|e|²`` ("quadratic")."""
    if reward_shape == "quadratic":
        return -np.sum(e * e, axis=-1)
    reward = -(np.hypot(e[..., 0], e[..., 1]) + np.abs(e[..., 2]))
    if reward_shape == "squared":
        reward = -reward * reward
    return reward
