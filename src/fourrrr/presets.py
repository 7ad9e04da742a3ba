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


SERVO_NOISE_RAD = 4e-6  # Gaussian settle scatter of each servo, 1 sigma [rad]
SERVO_SLIP_PROB = 0.10  # chance that a settle ends with a slip [-]
SERVO_SLIP_RAD = 7e-5  # size of such a slip, 1 sigma [rad]
CLEARANCE_MM = 0.002  # radial clearance of the passive joints B_n, C_n [mm]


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


# The paper preset's numbers, found by ``python scripts/tune_paper_preset.py --trials 300``
# (seed 0): the geometric errors reproduce Table V "before" over the 48 poses, the reducer
# transmission errors (period 15° of joint angle, ~0.06°) what the paper's method leaves
# ("after") on the dense grid. Noise and clearance set Table III's repeatability (SPEC §5, §7).
PAPER_ERRORS = np.array([-1.1481078918999298e-03,  7.0512042299118324e-02, -1.4135668442088185e-04,
       -3.5952010006327091e-02,  2.7435230055089838e-01, -3.0756188993112773e-02,
        7.1939020759799813e-02, -1.5938318835161430e-03, -2.2846898230053658e-02,
       -1.1904521076644482e-04,  1.3090961958005556e-01, -2.5815517288475465e-02,
        1.5240210207168917e-01, -4.6489370079963704e-02, -1.7901787246826864e-03,
        7.8957865997407062e-02, -7.0481676344573408e-04,  5.1573992475480385e-03,
       -6.8797580683979065e-02,  6.7627955527326524e-03,  9.2039702394180051e-02,
       -1.0375986241047703e-03,  1.2684051440281582e-01,  3.7885794253425835e-04,
       -9.3809376157549418e-02,  3.1159617859476650e-02, -1.7608380528123080e-02,
       -1.1432363004764222e-01])  # [rad, mm], SPEC §2 order
PAPER_NONGEOMETRIC = NonGeometric(
    encoder_bits=20,  # Yaskawa 20-bit encoder, read behind the reducer
    transmission_amp_rad=np.array([[1.0718016149150402e-03, 4.7281593085649484e-05],
       [8.4242591782254014e-04, 3.7162884340725189e-05],
       [1.1184134306650559e-03, 4.9337832668242576e-05],
       [8.2954738695126924e-04, 3.6594759187970440e-05]]),
    transmission_phase_rad=np.array([[ 2.332592282971387   ,  0.3746485083758194  ],
       [ 2.073279193619502   , -0.049359912029648186],
       [ 1.0289796633809123  , -0.6353007537721753  ],
       [ 1.255132682136445   ,  1.9633759146346372  ]]),
    transmission_period_rad=2 * np.pi / 24,  # 15° of joint angle
    servo_noise_rad=SERVO_NOISE_RAD,
    servo_slip_prob=SERVO_SLIP_PROB,
    servo_slip_rad=SERVO_SLIP_RAD,
    clearance_mm=CLEARANCE_MM,
)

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
