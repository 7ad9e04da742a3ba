"""Named robots: the embedded default ``"paper"`` robot, the same robot without its reducers'
dead band (``"paper-no-backlash"``, the robot of ``FourRRR-v0`` and of every result before issue
27), the error-free ``"nominal"`` one, and random robots of the same kind (for multi-robot
studies), on the paper's 4RRR or on any robot description (SPEC §11).

A preset fixes the true geometry (7n errors) and the non-geometric errors. ``robot_spec(name)``
gives the embedded robot; ``robot_spec(name, robot_seed=k)`` draws robot k of that kind
from the preset's tolerances. The presets are defined on the paper's robot; for another robot
(``robot=``) the ``"paper"`` preset draws that robot's 7n errors with the paper's tolerances and
gives each chain transmission errors of the paper's size (:meth:`Preset.spec_for`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from fourrrr.errors import InputError
from fourrrr.model.description import DEFAULT_ROBOT, RobotDescription, expect_robot
from fourrrr.model.geometry import PARAMS_PER_CHAIN, Geometry, random_errors
from fourrrr.model.nongeometric import NonGeometric
from fourrrr.robots.analytic import SERVO_STIFFNESS, AnalyticRobot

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
        return {
            "name": self.name,
            "geometry": self.geometry.to_dict(),
            "nongeometric": self.nongeometric.to_dict(),
            "stiffness": self.stiffness,
        }


# The paper preset's numbers, found by ``python scripts/tune_paper_preset.py --trials 300``
# (seed 0), then refined with noise on by ``... --from-preset --trials 200`` and centred on Table V's
# "before" interval by a common base shift: the geometric errors reproduce Table V "before" over the 48 poses, the reducer
# transmission errors (period 15° of joint angle, ~0.06°) what the paper's method leaves
# ("after") on the dense grid. Noise and clearance set Table III's repeatability (SPEC §5, §7).
PAPER_ERRORS = np.array(
    [
        -8.0311024720185881e-04,
        5.4495661037385602e-02,
        -1.1946378767783302e-04,
        -3.3727407696846394e-02,
        -9.5384166361606737e-03,
        1.5893703568321330e-01,
        6.9843326865148422e-02,
        -1.4069337077371720e-03,
        -2.8501405917406335e-02,
        -1.2614596403720733e-04,
        1.1563921882627384e-01,
        -3.5066092402548399e-01,
        3.5179543400609786e-01,
        -6.8007965382405666e-02,
        -2.6358454565514858e-03,
        8.9640494312539634e-02,
        -1.0036595423351445e-03,
        5.4961736179885562e-03,
        -3.8215017935201878e-01,
        1.9527044613454536e-01,
        1.0766050290273810e-01,
        -9.6856611926550559e-04,
        9.6200172094726727e-02,
        3.2531508089312945e-04,
        -9.9245065554642728e-02,
        -2.8857337265533400e-01,
        1.6821545698958199e-01,
        -1.1497541324796887e-01,
    ]
)  # [rad, mm], SPEC §2 order
PAPER_NONGEOMETRIC = NonGeometric(
    encoder_bits=20,  # Yaskawa 20-bit encoder, read behind the reducer
    transmission_amp_rad=np.array(
        [
            [9.0981865522931217e-04, 4.0135856150669342e-05],
            [8.4163171264392566e-04, 3.7127848672221602e-05],
            [9.2535074001634510e-04, 4.0821040519168825e-05],
            [1.0451332909360870e-03, 4.6105143241664996e-05],
        ]
    ),
    transmission_phase_rad=np.array(
        [
            [2.1251695988541384, 0.3656990433129846],
            [2.1173886173660303, -0.11350437266793914],
            [1.1404147036681378, -0.6761855355813786],
            [1.2109080942294892, 2.019592883272987],
        ]
    ),
    transmission_period_rad=2 * np.pi / 24,  # 15° of joint angle
    servo_noise_rad=SERVO_NOISE_RAD,
    servo_slip_prob=SERVO_SLIP_PROB,
    servo_slip_rad=SERVO_SLIP_RAD,
    clearance_mm=CLEARANCE_MM,
)

# Reducer backlash (issue 27), on the paper preset: a dead band of 0.3-0.6 arcmin (0.005-0.01°) per
# servo, drawn uniformly. The paper's servos are Yaskawa Sigma-V motors behind an unnamed reducer (§5).
# Precision servo reducers of this class are specified at or below 1 arcmin (harmonic drives below
# ~20 arcsec to 1 arcmin lost motion, reduced-backlash precision planetaries about 1 arcmin, standard
# planetaries about 3 arcmin: e.g. robotics.zhinno.com/blog/robot-joint-backlash-explained.html); the
# issue's measured case had 0.005-0.01° per joint. At the 4RRR's ~100 mm links 0.0075° moves an elbow
# by ~13 µm, tens of times the servo scatter (SERVO_NOISE_RAD: 0.4 µm).
BACKLASH_MIN_RAD = float(np.radians(0.005))  # [rad]
BACKLASH_MAX_RAD = float(np.radians(0.01))  # [rad]
BACKLASH_RAD = np.radians([0.0062, 0.0089, 0.0071, 0.0095])  # the embedded "paper" robot's, one per servo [rad]
BACKLASH_NONGEOMETRIC = replace(PAPER_NONGEOMETRIC, backlash_rad=BACKLASH_RAD)

PAPER_PRESET = "paper"  # the default robot of every command and study
# The paper's robot without a dead band: FourRRR-v0's and PlanarRRR-v0's default, so that their
# seeded episodes never change, and the robot of every result from before issue 27. Robot k of it
# is robot k of "paper" but for the dead band (drawn last).
NO_BACKLASH_PRESET = "paper-no-backlash"

# Tolerances for drawing further robots of the paper's kind (1 sigma).
PAPER_ANGLE_SIGMA_RAD = np.radians(0.05)
PAPER_LENGTH_SIGMA_MM = 0.05


@dataclass(frozen=True)
class Preset:
    """A kind of robot: its embedded robot, and the tolerances that draw further robots of its kind.

    errors: the embedded robot's geometric errors on the paper's 4RRR, shape (28,) [rad, mm], SPEC §2
    order (all zero: the kind is error-free on any robot). angle_sigma_rad, length_sigma_mm: 1 sigma
    of a drawn robot's errors; None: the kind has only the embedded robot (a robot_seed gives that one).
    backlash_range_rad: a drawn robot's reducer dead bands, one per servo, uniform in this range
    (drawn after everything else, so the other errors of robot k are those of the kind without it).
    """

    errors: npt.NDArray[np.float64]
    nongeometric: NonGeometric
    angle_sigma_rad: float | None = None
    length_sigma_mm: float | None = None
    backlash_range_rad: tuple[float, float] | None = None  # a drawn robot's dead band per servo, uniform [rad]

    def spec(self, name: str, robot_seed: int | None = None) -> RobotSpec:
        """The embedded robot; with ``robot_seed`` (and tolerances), robot k of this kind."""
        if robot_seed is None or self.angle_sigma_rad is None or self.length_sigma_mm is None:
            return RobotSpec(name, Geometry.from_errors(self.errors), self.nongeometric)
        phase = self.nongeometric.transmission_phase_rad
        if phase is None:
            raise RuntimeError("NonGeometric.transmission_phase_rad unset: its __post_init__ always sets it")
        rng = np.random.default_rng(robot_seed)
        d = random_errors(rng, self.angle_sigma_rad, self.length_sigma_mm, self.errors.size // PARAMS_PER_CHAIN)
        ng = replace(
            self.nongeometric,
            transmission_phase_rad=rng.uniform(0, 2 * np.pi, phase.shape),
        )
        return RobotSpec(f"{name}#{robot_seed}", Geometry.from_errors(d), self._with_backlash(ng, rng, phase.shape[0]))

    def _with_backlash(self, ng: NonGeometric, rng: np.random.Generator, n_chains: int) -> NonGeometric:
        """``ng`` with dead bands drawn from ``backlash_range_rad`` (unchanged without a range)."""
        if self.backlash_range_rad is None:
            return ng
        return replace(ng, backlash_rad=rng.uniform(*self.backlash_range_rad, n_chains))

    def spec_for(self, name: str, robot: RobotDescription, robot_seed: int | None = None) -> RobotSpec:
        """This kind of robot on another description ``robot`` (n chains).

        An error-free kind stays error-free, without non-geometric errors. Otherwise the robot's 7n
        errors are drawn with the kind's tolerances from ``robot_seed`` (None: 0), and each chain gets
        the transmission harmonics of the embedded robot's mean size with phases drawn likewise; the
        other non-geometric errors are the embedded robot's. A kind without tolerances has only the
        paper's robot.
        """
        n = robot.n_chains
        if not np.any(self.errors):
            return RobotSpec(f"{name}@{robot.name}", Geometry.nominal(robot), NonGeometric.off())
        if self.angle_sigma_rad is None or self.length_sigma_mm is None:
            raise InputError(f"preset {name!r} is defined only on the paper's robot, not on {robot.name!r}")
        seed = 0 if robot_seed is None else robot_seed
        rng = np.random.default_rng(seed)
        d = random_errors(rng, self.angle_sigma_rad, self.length_sigma_mm, n)
        amp = self.nongeometric.transmission_amp_rad
        ng = replace(
            self.nongeometric,
            transmission_amp_rad=np.broadcast_to(amp.mean(axis=0), (n, amp.shape[1])).copy(),
            transmission_phase_rad=rng.uniform(0, 2 * np.pi, (n, amp.shape[1])),
        )
        tag = "" if robot_seed is None else f"#{robot_seed}"
        return RobotSpec(f"{name}@{robot.name}{tag}", Geometry.from_errors(d, robot), self._with_backlash(ng, rng, n))


#: The robot presets by name (a new kind of robot: a ``Preset`` and a line here).
PRESETS: dict[str, Preset] = {
    "nominal": Preset(np.zeros(PAPER_ERRORS.size), NonGeometric.off()),
    # the paper's robot with its reducers' dead band (issue 27); FourRRR-Backlash-v0 (issue 26)
    PAPER_PRESET: Preset(
        PAPER_ERRORS,
        BACKLASH_NONGEOMETRIC,
        PAPER_ANGLE_SIGMA_RAD,
        PAPER_LENGTH_SIGMA_MM,
        (BACKLASH_MIN_RAD, BACKLASH_MAX_RAD),
    ),
    NO_BACKLASH_PRESET: Preset(PAPER_ERRORS, PAPER_NONGEOMETRIC, PAPER_ANGLE_SIGMA_RAD, PAPER_LENGTH_SIGMA_MM),
}


def robot_spec(
    name: str = PAPER_PRESET, robot_seed: int | None = None, robot: RobotDescription = DEFAULT_ROBOT
) -> RobotSpec:
    """The preset's robot; with ``robot_seed``, a random robot of the same kind.

    robot: the robot description; the paper's 4RRR (the default): the preset as defined; another
    robot: :meth:`Preset.spec_for`.
    """
    try:
        preset = PRESETS[name]
    except KeyError:
        raise InputError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}") from None
    if expect_robot(robot, f"robot_spec {name!r}") != DEFAULT_ROBOT:
        return preset.spec_for(name, robot, robot_seed)
    return preset.spec(name, robot_seed)


def preset_geometry(name: str, robot: RobotDescription = DEFAULT_ROBOT) -> Geometry:
    """The true geometry of a preset's embedded robot (``"nominal"``: no errors) on ``robot`` (default: the paper's)."""
    return robot_spec(name, robot=robot).geometry


def _analytic(spec: RobotSpec, nongeometric: NonGeometric, seed: int | None):
    return AnalyticRobot(spec.geometry, nongeometric, seed=seed, stiffness=spec.stiffness)


def _pymunk(spec: RobotSpec, nongeometric: NonGeometric, seed: int | None):
    from fourrrr.robots.pymunk_robot import PymunkRobot  # pymunk is imported only by who simulates with it

    return PymunkRobot(spec.geometry, nongeometric=nongeometric, seed=seed, stiffness=spec.stiffness)


#: Robot backends by name: (spec, non-geometric errors, servo-noise seed) -> robot.
BACKENDS = {"pymunk": _pymunk, "analytic": _analytic}


def make_robot(
    preset: str = PAPER_PRESET,
    *,
    backend: str = "pymunk",
    seed: int | None = 0,
    nongeometric: bool = True,
    robot_seed: int | None = None,
    robot: RobotDescription = DEFAULT_ROBOT,
):
    """Build a robot of a preset. backend: ``"pymunk"`` (rigid-body sim) or ``"analytic"``.

    seed: the servo-noise stream. nongeometric=False switches every non-geometric error off.
    robot: the robot description (default: the paper's 4RRR).
    """
    spec = robot_spec(preset, robot_seed, robot)
    ng = spec.nongeometric if nongeometric else NonGeometric.off()
    if backend not in BACKENDS:
        raise InputError(f"backend must be {' or '.join(map(repr, BACKENDS))}, got {backend!r}")
    return BACKENDS[backend](spec, ng, seed)
