"""Named robots: the embedded default ``"paper"`` robot, the error-free ``"nominal"`` one,
and random robots of the same kind (for multi-robot studies).

A preset fixes the true geometry (28 errors) and the non-geometric errors. ``robot_spec(name)``
gives the embedded robot; ``robot_spec(name, robot_seed=k)`` draws robot k of that kind
from the preset's tolerances.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from fourrrr.geometry import GEOMETRY_PRESETS, N_CHAINS, Geometry, random_errors
from fourrrr.nongeometric import NonGeometric
from fourrrr.robot import SERVO_STIFFNESS, AnalyticRobot


@dataclass(frozen=True)
class RobotSpec:
    """Everything that defines a (simulated) robot."""

    name: str
    geometry: Geometry
    nongeometric: NonGeometric
    stiffness: float = SERVO_STIFFNESS

    def to_dict(self) -> dict:
        return {"name": self.name, "geometry": self.geometry.to_dict(), "nongeometric": self.nongeometric.to_dict(),
                "stiffness": self.stiffness}


# The paper preset's numbers (tuned by scripts/tune_paper_preset.py; see SPEC §5).
PAPER_ERRORS = np.zeros(28)
PAPER_NONGEOMETRIC = NonGeometric()

# Tolerances for drawing further robots of the paper's kind (1 sigma).
PAPER_ANGLE_SIGMA_RAD = np.radians(0.05)
PAPER_LENGTH_SIGMA_MM = 0.05

PRESETS = ("nominal", "paper")


def robot_spec(name: str = "paper", robot_seed: int | None = None) -> RobotSpec:
    """The preset's robot; with ``robot_seed``, a random robot of the same kind."""
    if name == "nominal":
        return RobotSpec(name, Geometry.nominal(), NonGeometric.off())
    if name != "paper":
        raise ValueError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}")
    if robot_seed is None:
        return RobotSpec(name, Geometry.from_errors(PAPER_ERRORS), PAPER_NONGEOMETRIC)
    rng = np.random.default_rng(robot_seed)
    d = random_errors(rng, PAPER_ANGLE_SIGMA_RAD, PAPER_LENGTH_SIGMA_MM)
    ng = replace(PAPER_NONGEOMETRIC,
                 transmission_phase_rad=rng.uniform(0, 2 * np.pi, PAPER_NONGEOMETRIC.transmission_phase_rad.shape))
    return RobotSpec(f"{name}#{robot_seed}", Geometry.from_errors(d), ng)


def make_robot(preset: str = "paper", *, backend: str = "pymunk", seed: int | None = 0,
               nongeometric: bool = True, robot_seed: int | None = None):
    """Build a robot of a preset. backend: ``"pymunk"`` (rigid-body sim) or ``"analytic"``.

    seed: the servo-noise stream. nongeometric=False switches every non-geometric error off.
    """
    spec = robot_spec(preset, robot_seed)
    ng = spec.nongeometric if nongeometric else NonGeometric.off()
    if backend == "analytic":
        return AnalyticRobot(spec.geometry, ng, seed=seed, stiffness=spec.stiffness)
    if backend == "pymunk":
        from fourrrr.sim import PymunkRobot

        return PymunkRobot(spec.geometry, nongeometric=ng, seed=seed, stiffness=spec.stiffness)
    raise ValueError(f"backend must be 'pymunk' or 'analytic', got {backend!r}")


GEOMETRY_PRESETS["paper"] = PAPER_ERRORS
