"""How many poses the story's fits need (:func:`minimum_training_poses`) and the check that a plan or
a lab's campaign has them (:func:`check_training_poses`): the geometric calibration's identifiable
parameters, and the structured MLP's joint re-identification of those with a Fourier term per chain.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from fourrrr.calibration import CalibrationError, check_pose_count, identifiable_parameters
from fourrrr.compensation.registry import DEFAULT_CALIBRATION
from fourrrr.compensation.residual_mlp import DEFAULTS as HP
from fourrrr.model.description import DEFAULT_ROBOT, RobotDescription, expect_robot

__all__ = ["check_training_poses", "minimum_training_poses"]


def _reidentification_unknowns(
    targets: npt.ArrayLike, harmonics: int, robot: RobotDescription = DEFAULT_ROBOT
) -> tuple[int, int]:
    """(identifiable geometric parameters, Fourier coefficients) the structured MLP's re-identification solves for."""
    from fourrrr.compensation.residual_mlp import FourierFeatures

    desc = robot
    n = desc.n_chains
    width = FourierFeatures(int(harmonics), (0.0,) * n, (1.0,) * n).width
    return identifiable_parameters(targets, desc), n * width


def minimum_training_poses(
    targets: npt.ArrayLike, harmonics: int = HP.harmonics, robot: RobotDescription = DEFAULT_ROBOT
) -> int:
    """Fewest poses :func:`fit_all` can determine its parameters from, on a plan of targets (m, 3).

    The geometric calibration needs ``calibration.minimum_poses`` (its identifiable parameters p);
    the structured MLP then re-identifies them jointly with a linear Fourier joint-error term per
    chain (``learned.reidentify``: n chains × ``FourierFeatures.width`` = 2n × harmonics coefficients),
    so its 3 equations per pose must at least match those p + 2nh unknowns (its ridge only holds what
    no pose sees). For the paper's 4RRR, 48 poses at phi = 0 carry 144 equations for the default 20 + 96.
    """
    from fourrrr.calibration.pose_count import minimum_poses

    desc = robot
    unknowns = sum(_reidentification_unknowns(targets, harmonics, desc))
    return max(minimum_poses(targets, DEFAULT_CALIBRATION, desc), -(-unknowns // 3))


def check_training_poses(
    targets: npt.ArrayLike,
    harmonics: int = HP.harmonics,
    robot: RobotDescription = DEFAULT_ROBOT,
    select: bool = False,
) -> None:
    """Raise ``CalibrationError`` when targets (m, 3) are fewer than :func:`minimum_training_poses`
    at ``harmonics``, or with ``select`` (the cross-validation chooses the capacity, among the sizes
    these targets determine) at its smallest candidate."""
    from fourrrr.compensation.residual_mlp.selection import HARMONIC_CANDIDATES

    desc = expect_robot(robot, "check_training_poses")
    t = np.asarray(targets, dtype=np.float64).reshape(-1, 3)
    check_pose_count(t, DEFAULT_CALIBRATION, desc)
    h = min(HARMONIC_CANDIDATES) if select else harmonics
    n, need = t.shape[0], minimum_training_poses(t, h, desc)
    if n < need:
        p, coef = _reidentification_unknowns(t, h, desc)
        nc = desc.n_chains
        at = f"the cross-validation's smallest basis, {h} harmonics" if select else f"--harmonics {h}"
        raise CalibrationError(
            f"{n} poses give {3 * n} equations, fewer than the {p + coef} unknowns of the structured MLP's "
            f"re-identification ({p} identifiable geometric parameters + {nc} chains × {coef // nc} "
            f"Fourier coefficients at {at}): measure at least {need} poses"
            + ("" if select else ", or lower --harmonics")
        )
