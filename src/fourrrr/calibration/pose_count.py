"""How many parameters a plan of a robot can identify, and how many poses a calibration needs.

:func:`identifiable_parameters` says how many parameters a plan of a robot can identify: 7n with
phi varied, 5n at one orientation (measured on the robot's own stacked matrix, not taken from the
formula); :func:`minimum_poses` says how many poses a plan needs; :func:`plan_identifiability`
gives the rank, singular values and null space of a plan before anything is measured.
"""

from __future__ import annotations

import functools

import numpy as np
import numpy.typing as npt

from fourrrr.calibration.identifiability import RANK_RTOL_EXACT, Identifiability, identifiability_of
from fourrrr.calibration.identification import (
    COMPENSATION_METHODS,
    GEOMETRIC_METHOD,
    IDENTIFICATION_METHODS,
    OURS,
    PAPER,
    RobotLike,
    robot_of,
    stacked_jacobian,
)
from fourrrr.errors import CalibrationError, InputError
from fourrrr.measure import RANK_RTOL_WEIGHTED, parameter_scale, plan, repeat_groups, row_weights
from fourrrr.model.description import DEFAULT_ROBOT, RobotDescription
from fourrrr.model.geometry import Geometry

PHI_VARIED_RAD = 1e-9  # a plan whose orientations span more than this varies phi [rad]
#: The plans over which :func:`identifiable_parameters` measures a robot's rank: one orientation, phi varied.
RANK_PLANS = {False: "paper48", True: "varied-phi"}


def plan_identifiability(
    targets: npt.ArrayLike, robot: RobotLike = DEFAULT_ROBOT, method: str = OURS
) -> Identifiability:
    """What a plan of targets (m, 3) [mm, mm, rad] can identify on a robot, before any measurement:
    the SVD of its stacked matrix about the nominal model at the targets, as the identification of
    ``method`` weighs it (``"ours"``: Je_W with the robot's stiffnesses, noise-weighted rows, scaled
    columns, rank cut ``RANK_RTOL_WEIGHTED``; ``"paper"``: Je in raw units, cut ``RANK_RTOL_EXACT``).
    The null space is named with the robot's parameter names."""
    if method not in IDENTIFICATION_METHODS:
        raise InputError(f"method must be one of {', '.join(IDENTIFICATION_METHODS)}, got {method!r}")
    base = Geometry.nominal(robot_of(robot))
    t = np.asarray(targets, dtype=np.float64).reshape(-1, 3)
    if method == PAPER:
        a = stacked_jacobian(base, t, weighted=False)
        return identifiability_of(a, np.ones(base.n_params), RANK_RTOL_EXACT, base.param_names)[0]
    scale = parameter_scale(base.n_chains)
    a = stacked_jacobian(base, t, weighted=True) * row_weights(t.shape[0])[:, None] / scale[None, :]
    return identifiability_of(a, scale, RANK_RTOL_WEIGHTED, base.param_names)[0]


@functools.lru_cache(maxsize=32)
def _robot_rank(robot: RobotDescription, phi_varied: bool) -> int:
    return plan_identifiability(plan(RANK_PLANS[phi_varied], robot=robot), robot).rank


def identifiable_parameters(targets: npt.ArrayLike, robot: RobotLike = DEFAULT_ROBOT) -> int:
    """Parameters a plan of targets (m, 3) [mm, mm, rad] can identify on ``robot`` (default: the
    paper's 4RRR): 7n with phi varied; 5n at a single orientation, where each chain's dbeta, dL3
    merge with its dXO, dYO (moving C_n in the platform at fixed phi moves it as a shift of O_n would;
    SPEC §8). Not taken on trust from the formula: the rank of the robot's stacked matrix
    (:func:`plan_identifiability`) over its 48-pose plan of that kind (:data:`RANK_PLANS`, scaled to
    its workspace), measured once per robot. The paper's 4RRR: 20 and 28; the shipped 3RRR: 15 and
    21; the asymmetric 4RRR: 20 and 28."""
    phi = np.asarray(targets, dtype=np.float64).reshape(-1, 3)[:, 2]
    return _robot_rank(robot_of(robot), bool(np.ptp(phi) > PHI_VARIED_RAD) if phi.size else False)


def minimum_poses(targets: npt.ArrayLike, method: str = GEOMETRIC_METHOD, robot: RobotLike = DEFAULT_ROBOT) -> int:
    """Fewest poses a calibration of ``method`` needs on this plan of ``robot`` (default: the paper's):
    as many as its identifiable parameters p (:func:`identifiable_parameters`: 5n at one orientation,
    7n with phi varied; the paper's 4RRR: 20 and 28).

    Each pose gives 3 equations (δx, δy, δφ). With m >= p poses the fit spends on average at most one
    of them per pose, and the outlier test keeps the other 2 m >= 2 p to judge each pose by the rest;
    with fewer, a pose's own residual is mostly fitted away (its leverage nears 1) and a wrong row
    could not be seen. m counts **distinct** poses (:func:`distinct_poses`): a target measured k
    times gives the same 3 equations k times, which average the noise but say nothing more about the
    geometry (the stacked matrix has the same rank), and its repeats cannot test it against the rest. Every method identifies the same p parameters (the paper's unweighted Je has
    the same rank as ours, IDW adds none); ``method`` is one of :data:`COMPENSATION_METHODS` or
    :data:`IDENTIFICATION_METHODS`.
    """
    if method not in COMPENSATION_METHODS and method not in IDENTIFICATION_METHODS:
        raise InputError(
            f"method must be one of {', '.join([*COMPENSATION_METHODS, *IDENTIFICATION_METHODS])}, got {method!r}"
        )
    return identifiable_parameters(targets, robot)


def distinct_poses(targets: npt.ArrayLike) -> int:
    """How many different target poses targets (m, 3) [mm, mm, rad] hold: a target measured several
    times counts once (exact equality, :func:`fourrrr.measure.repeat_groups`)."""
    groups = repeat_groups(targets)
    return int(groups.max()) + 1 if groups.size else 0


def check_pose_count(targets: npt.ArrayLike, method: str = GEOMETRIC_METHOD, robot: RobotLike = DEFAULT_ROBOT) -> None:
    """Raise :class:`CalibrationError` when targets (m, 3) hold fewer distinct poses than
    :func:`minimum_poses` (repeats of a target count once)."""
    t = np.asarray(targets, dtype=np.float64).reshape(-1, 3)
    desc = robot_of(robot)
    n, p, need = distinct_poses(t), identifiable_parameters(t, desc), minimum_poses(t, method, desc)
    if n < need:
        rows = t.shape[0]
        counted = f" ({rows} rows: repeats of a target count once)" if rows != n else ""
        why = (
            "phi varied"
            if p == desc.n_params
            else "one orientation, where dbeta and dL3 merge with dXO and dYO"
            if p == desc.n_params - 2 * desc.n_chains
            else f"rank {p} of this robot's {desc.n_params} parameters"
        )
        raise CalibrationError(
            f"{n} {'distinct ' if counted else ''}pose{'s' if n != 1 else ''}{counted}, fewer than the {p} "
            f"identifiable parameters of this plan ({why}): the {method} calibration needs at least {need} "
            f"{'distinct ' if counted else ''}poses (3 equations each: on average one for the fit, two to test each "
            f"pose against the others); measure at least {need} {'different ' if counted else ''}poses"
        )
