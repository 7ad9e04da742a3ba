"""Compensators: target poses in, joint commands out (SPEC §8).

Every compensator has ``command(target_poses) -> alpha_cmd`` and saves to / loads from one
model file (:mod:`fourrrr.io.model_file`). Compensation acts in joint space: the inverse
kinematics of the calibrated model, for a target pre-distorted by the error still predicted
there (:func:`predistort`). The kinds: :mod:`fourrrr.compensation.registry`.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from fourrrr.io.model_file import RobotRecord
from fourrrr.model.description import RobotDescription, robot_text


@runtime_checkable
class Compensator(Protocol):
    """Targets in, encoder commands out."""

    kind: str

    @property
    def robot(self) -> RobotDescription:
        """The robot it commands (the one its model file records)."""
        ...

    def command(self, target_poses: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Commands for targets (3,) or (m, 3) [mm, mm, rad] -> (n,) or (m, n) [rad], n the robot's chains."""
        ...

    def save(self, path: str | os.PathLike) -> object: ...  # some return the path they wrote


def robot_record(robot: RobotDescription) -> RobotRecord:
    """What a model file records of the robot it was calibrated for: its SHA-256 and robot-file text."""
    return RobotRecord(robot.sha256, robot_text(robot))


def predistort(
    targets: npt.NDArray[np.float64],
    error: Callable[[npt.NDArray[np.float64]], npt.NDArray[np.float64]],
    iterations: int,
) -> npt.NDArray[np.float64]:
    """Fixed point of ``x = target - error(x)``: the pose to ask the model for, shape (n, 3)."""
    x = targets.copy()
    for _ in range(iterations):
        x = targets - error(x)
    return x


def command_in_order(comp: Any, aims: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """``comp``'s commands (m, n) [rad] for the poses ``aims`` (m, 3) moved to in order: a compensator
    whose model depends on each joint's approach (``direction_dependent``, a backlash term) commands row
    i as approached from row i - 1 (row 0 from home); any other commands each row alone."""
    if getattr(comp, "direction_dependent", False):
        return np.asarray(comp.command(aims, approach="previous"), dtype=np.float64)
    return np.asarray(comp.command(aims), dtype=np.float64)
