"""The pieces of the pymunk model of an n-RRR: its bodies' masses, a joint, plain-float chain angles,
how a move settled."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pymunk

# --- physical model -----------------------------------------------------------------------
# The equilibrium does not depend on the masses; they shape the settling only. With the
# follower links and the platform light next to the driving links the platform's generalised
# mass is nearly proportional to its stiffness (both sum J_nᵀJ_n over the chains), so the three
# modes share one frequency sqrt(k / I_O) and one damping ratio.
DRIVING_LINK_MASS_KG = 1.0  # driving link O_n B_n, a uniform rod [kg]
FOLLOWER_LINK_MASS_KG = 0.05  # follower link B_n C_n, a uniform rod [kg]
PLATFORM_MASS_KG = 0.1  # moving platform [kg]
PLATFORM_RADIUS_OF_GYRATION_MM = 80.0  # platform moment of inertia = m r² [mm]
SPRING_DAMPING_RATIO = 0.25  # servo damping / critical damping 2 sqrt(k I_O) of the link about O_n [-]
# (0.25, not 1: in pymunk's step the damper acts implicitly on top of the explicit spring;
# swept with DT_S for the fewest steps to 1e-6 mm over 1 and 20 mm moves.)


@dataclass
class Joint:
    """A joint: its constraint, two bodies and an anchor on each (body-local) [mm]."""

    name: str
    constraint: pymunk.PivotJoint
    a: pymunk.Body
    anchor_a: tuple[float, float]
    b: pymunk.Body
    anchor_b: tuple[float, float]

    def set_anchor_b(self, anchor: tuple[float, float]) -> None:
        self.constraint.anchor_b = anchor
        self.anchor_b = anchor

    def set_anchor_a(self, anchor: tuple[float, float]) -> None:
        self.constraint.anchor_a = anchor
        self.anchor_a = anchor

    def gap(self) -> float:
        pa = self.a.local_to_world(self.anchor_a)
        pb = self.b.local_to_world(self.anchor_b)
        return math.hypot(pa.x - pb.x, pa.y - pb.y)


def rod_moment(mass: float, length: float) -> float:
    """Moment of inertia of a uniform rod about its centre [kg·mm²]."""
    return mass * length * length / 12.0


def chain_angles(ch: tuple[float, ...], x: float, y: float, phi: float) -> tuple[float, float, float, float]:
    """(alpha, theta, gamma, cos_arg) of one chain at a pose, in plain floats [rad].

    ch: (ox, oy, L1, L2, L3, beta, mode) [mm, mm, mm, mm, mm, rad, ±1] of the chain, its working mode
    the sign of the elbow angle."""
    ox, oy, l1, l2, l3, beta, mode = ch
    gamma = beta + phi
    cx, cy = x + l3 * math.cos(gamma), y + l3 * math.sin(gamma)
    dx, dy = cx - ox, cy - oy
    dist = math.hypot(dx, dy)
    cos_arg = (l1 * l1 + dist * dist - l2 * l2) / (2 * l1 * dist)
    alpha = math.atan2(dy, dx) + mode * math.acos(max(-1.0, min(1.0, cos_arg)))
    theta = math.atan2(cy - oy - l1 * math.sin(alpha), cx - ox - l1 * math.cos(alpha))
    return alpha, theta, gamma, cos_arg


@dataclass(frozen=True)
class SettleInfo:
    """How the last move settled.

    steps: time steps taken (all clearance passes); passes: settles (1 unless pins changed side);
    gap_mm: largest loop-closure gap over all joints [mm]; speed_mm_s: largest body linear speed
    [mm/s]; angular_speed_rad_s: largest body angular speed [rad/s].
    """

    steps: int
    passes: int
    gap_mm: float
    speed_mm_s: float
    angular_speed_rad_s: float


def describe_move(a: npt.NDArray[np.float64], turn: npt.NDArray[np.float64]) -> str:
    """The move, for a SimulationError: the command (n,) and the largest servo turn (n,) [rad]."""
    return (
        f"the move to alpha_cmd ({', '.join(f'{v:.6g}' for v in a)}) rad, servo turn up to "
        f"{float(np.max(np.abs(turn))):.3g} rad"
    )
