"""The pymunk robot's mechanism (SPEC §5, §11): its bodies, pivots and servo springs, assembled at a
pose, and where the passive joints' pins sit in their holes. :class:`fourrrr.robots.pymunk_robot.PymunkRobot`
builds its world with these and settles it; the conventions (body origins, angles, clearance) are
that module's doc."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pymunk

from fourrrr.model.geometry import Geometry
from fourrrr.model.nongeometric import NonGeometric
from fourrrr.robots.pymunk_parts import (
    DRIVING_LINK_MASS_KG,
    FOLLOWER_LINK_MASS_KG,
    PLATFORM_MASS_KG,
    PLATFORM_RADIUS_OF_GYRATION_MM,
    SPRING_DAMPING_RATIO,
    Joint,
    rod_moment,
)

# --- integrator ---------------------------------------------------------------------------
DT_S = 2.5e-3  # time step [s]; omega dt = sqrt(k / I_O) dt ≈ 1.25 at k = 5e9
SOLVER_ITERATIONS = 30  # pymunk constraint-solver iterations per step [-]
JOINT_BIAS_PER_STEP = 0.5  # fraction of a joint's position error corrected per step [-]


class Assembly:
    """The mixin that adds a robot's parts to its ``pymunk.Space`` (``_space``), recording them in
    ``_bodies``, ``_drivers``, ``_followers``, ``_springs`` and ``_joints``, from the chain constants
    ``_chains`` and servo stiffnesses ``_k`` the robot holds."""

    geometry: Geometry
    nongeometric: NonGeometric
    _space: pymunk.Space
    _platform: pymunk.Body
    _bodies: list[pymunk.Body]
    _drivers: list[pymunk.Body]
    _followers: list[pymunk.Body]
    _springs: list[pymunk.DampedRotarySpring]
    _joints: dict[str, Joint]
    _chains: list[tuple[float, ...]]
    _k: list[float]

    def add_base(self) -> pymunk.Body:
        """The static base: the space's static body, body frame = world frame (O_n are world points)."""
        return self._space.static_body

    def add_platform(self, pose: npt.NDArray[np.float64]) -> pymunk.Body:
        """The moving platform at ``pose`` (3,) [mm, mm, rad]."""
        body = pymunk.Body(PLATFORM_MASS_KG, PLATFORM_MASS_KG * PLATFORM_RADIUS_OF_GYRATION_MM**2)
        body.angle = float(pose[2])  # angle before position: pymunk turns a body about its centre of gravity
        body.position = (float(pose[0]), float(pose[1]))
        self._space.add(body)
        self._bodies.append(body)
        return body

    def _add_joint(
        self, name: str, a: pymunk.Body, anchor_a: tuple[float, float], b: pymunk.Body, anchor_b: tuple[float, float]
    ) -> None:
        c = pymunk.PivotJoint(a, b, anchor_a, anchor_b)
        c.error_bias = (1.0 - JOINT_BIAS_PER_STEP) ** (1.0 / DT_S)  # pymunk: error left after 1 s
        c.collide_bodies = False
        self._space.add(c)
        self._joints[name] = Joint(name, c, a, anchor_a, b, anchor_b)

    def add_chain(self, base: pymunk.Body, n: int, alpha: float, theta: float) -> None:
        """Chain n (0-based): driving link at angle alpha, follower at theta [rad], servo, joints O, B, C."""
        ox, oy, l1, l2, l3, beta, _ = self._chains[n]
        k = self._k[n]
        drive = pymunk.Body(DRIVING_LINK_MASS_KG, rod_moment(DRIVING_LINK_MASS_KG, l1))
        drive.center_of_gravity = (l1 / 2, 0.0)
        drive.angle = alpha
        drive.position = (ox, oy)
        follow = pymunk.Body(FOLLOWER_LINK_MASS_KG, rod_moment(FOLLOWER_LINK_MASS_KG, l2))
        follow.center_of_gravity = (l2 / 2, 0.0)
        follow.angle = theta
        follow.position = drive.local_to_world((l1, 0.0))
        self._space.add(drive, follow)
        self._bodies += [drive, follow]
        self._drivers.append(drive)
        self._followers.append(follow)
        self._add_joint(f"O{n + 1}", base, (ox, oy), drive, (0.0, 0.0))
        self._add_joint(f"B{n + 1}", drive, (l1, 0.0), follow, (0.0, 0.0))
        self._add_joint(f"C{n + 1}", follow, (l2, 0.0), self._platform, (l3 * math.cos(beta), l3 * math.sin(beta)))
        i_o = rod_moment(DRIVING_LINK_MASS_KG, l1) + DRIVING_LINK_MASS_KG * (l1 / 2) ** 2  # about O_n
        damping = SPRING_DAMPING_RATIO * 2.0 * math.sqrt(k * i_o)
        # pymunk's rotary spring drives angle(a) - angle(b) to rest_angle: a = link, b = base.
        spring = pymunk.DampedRotarySpring(drive, base, alpha, k, damping)
        self._space.add(spring)
        self._springs.append(spring)

    def _place_pins(self, side: npt.NDArray[np.float64]) -> None:
        """Put the pins of B_n, C_n on their hole walls: follower anchors ±c along the link axis."""
        c = self.nongeometric.effective_clearance_mm
        for n in range(self.geometry.n_chains):
            s = float(side[n]) * c
            self._joints[f"B{n + 1}"].set_anchor_b((-s, 0.0))
            self._joints[f"C{n + 1}"].set_anchor_a((self._chains[n][3] + s, 0.0))
