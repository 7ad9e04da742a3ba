"""The robot interface, and the analytic robot (compliant equilibrium plus non-geometric errors).

A robot takes commanded encoder angles and settles somewhere; the true pose is what a
laser tracker then measures. :class:`AnalyticRobot` computes that pose in closed-loop
form (``model.forward`` with the servo model, SPEC §5) and is the fast stand-in for
:class:`fourrrr.robots.pymunk_robot.PymunkRobot`, the rigid-body simulation. Both follow :class:`Robot`.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from fourrrr.errors import InputError, UnreachableMoveError
from fourrrr.model import WorkspaceError, chain_state, forward
from fourrrr.model.geometry import I_DL2, PARAMS_PER_CHAIN, Geometry
from fourrrr.model.nongeometric import NonGeometric

SERVO_STIFFNESS = 5e9  # servo position-loop stiffness k of relative stiffness 1 [kg·mm²/s²/rad] (= 5000 N·m/rad)
TORQUE_TO_NM = 1e-6  # kg·mm²/s² -> N·m
CLEARANCE_FLOAT_FORCE = 1.0  # below this axial load a pin floats and keeps its side [kg·mm/s² = mN]


@runtime_checkable
class Robot(Protocol):
    """What every robot offers: command the n servos, settle, report the true pose.

    A real robot's driver has no true pose; it stands behind the measurement interface
    (``fourrrr.measure.campaign``) instead. A robot whose failed ``move`` raises a
    :class:`MoveError` and leaves it as before (both robots here) says so with the class
    attribute ``restores_failed_move = True`` (read through ``fourrrr.measure.cell``).
    """

    geometry: Geometry

    def move(self, alpha_cmd: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Drive to encoder angles alpha_cmd (n,) [rad]; return the settled pose (3,) [mm, mm, rad]."""
        ...

    @property
    def servo_torques_Nm(self) -> npt.NDArray[np.float64]:
        """Servo torques after the last move, shape (n,) [N·m]."""
        ...

    def reseed(self, seed: int | None) -> None:
        """Restart the robot's random stream (servo noise) and its joint history."""
        ...


def check_command(alpha_cmd: npt.ArrayLike, n_chains: int) -> npt.NDArray[np.float64]:
    """Validate one command of a robot of ``n_chains`` chains, shape (n_chains,) [rad]; a clear
    error naming the chain otherwise."""
    a = np.asarray(alpha_cmd, dtype=np.float64)
    if a.shape != (n_chains,):
        raise InputError(f"alpha_cmd: expected {n_chains} joint angles [rad], got shape {a.shape}")
    for n in range(n_chains):
        if not np.isfinite(a[n]):
            raise InputError(f"alpha_cmd: chain {n + 1} angle is {a[n]}, must be finite")
    return a


def follower_tension(
    geometry: Geometry, pose: npt.NDArray[np.float64], rest: npt.NDArray[np.float64], stiffness: float = SERVO_STIFFNESS
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Servo torques and follower-link tensions at a settled pose.

    rest: true rest angles of the servo springs (n,) [rad]. stiffness: the servo stiffness of
    relative stiffness 1 [kg·mm²/s²/rad]; chain n's servo is ``stiffness * k_n`` with the robot
    description's relative stiffness k_n (:func:`chain_stiffness`). Returns (torque (n,)
    [kg·mm²/s²], tension (n,) [kg·mm/s²], positive = tension). The follower link is a
    two-force member, so torque balance on the driving link gives
    ``tau + L1 T sin(theta - alpha) = 0``.
    """
    state = chain_state(geometry, pose[None, :])
    alpha, theta = state.alpha[0], state.theta[0]
    torque = chain_stiffness(geometry, stiffness) * (rest - alpha)
    tension = -torque / (geometry.L1 * np.sin(theta - alpha))
    return torque, tension


def chain_stiffness(geometry: Geometry, stiffness: float = SERVO_STIFFNESS) -> npt.NDArray[np.float64]:
    """Absolute servo stiffness of every chain, ``stiffness * k_n``, shape (n,) [kg·mm²/s²/rad]."""
    return stiffness * geometry.stiffness


class SettledState:
    """What a robot knows after a move: its settled pose and servo torques (shared by the backends)."""

    _pose: npt.NDArray[np.float64]
    _torque: npt.NDArray[np.float64]

    @property
    def pose(self) -> npt.NDArray[np.float64]:
        """Pose after the last move (3,) [mm, mm, rad]."""
        return self._pose.copy()

    @property
    def servo_torques_Nm(self) -> npt.NDArray[np.float64]:
        """Servo spring torques k_n (rest - alpha) after the last move, shape (n,) [N·m]."""
        return self._torque * TORQUE_TO_NM


class AnalyticRobot(SettledState):
    """An n-RRR as the analytic compliant equilibrium, with non-geometric errors.

    geometry: the true geometry (its ``robot`` gives the chains, their working modes and relative
    stiffnesses). nongeometric: error sources (default: none; transmission harmonics, if any, one
    row per chain). seed: servo noise stream. stiffness: the servo stiffness of relative stiffness
    1 [kg·mm²/s²/rad]. For n >= 4 chains the pose is the stiffness-weighted equilibrium; for a 3RRR
    the exact forward kinematics on the assembly nearest the previous pose. Clearance enters as an effective follower length ``L2 ± 2c`` by the sign
    of the link's tension, with hysteresis below ``CLEARANCE_FLOAT_FORCE``.
    A command out of reach raises :class:`UnreachableMoveError` and spends no noise draw.
    """

    restores_failed_move = True  # see MoveError

    def __init__(
        self,
        geometry: Geometry,
        nongeometric: NonGeometric | None = None,
        seed: int | None = 0,
        stiffness: float = SERVO_STIFFNESS,
    ):
        self.geometry = geometry
        self.nongeometric = nongeometric if nongeometric is not None else NonGeometric.off()
        self.nongeometric.check_chains(geometry.n_chains)
        self.stiffness = float(stiffness)
        self.reseed(seed)

    def reseed(self, seed: int | None) -> None:
        self._rng = np.random.default_rng(seed)
        n = self.geometry.n_chains
        self._side = np.zeros(n)  # pin side per follower link: +1 tension, -1 compression, 0 centred
        self._pose = np.zeros(3)
        self._torque = np.zeros(n)
        self._last_held: npt.NDArray[np.float64] | None = None  # the held command of the last move (backlash)
        self._direction = np.zeros(n)  # each joint's last direction of motion: +1, -1, 0 (assembled centred)

    def _with_clearance(self, side: npt.NDArray[np.float64]) -> Geometry:
        c = self.nongeometric.effective_clearance_mm
        if c == 0.0 or not np.any(side):
            return self.geometry
        d = self.geometry.errors.copy()
        d[I_DL2::PARAMS_PER_CHAIN] += 2 * c * side
        return self.geometry.with_errors(d)

    def move(self, alpha_cmd: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Settle at encoder angles alpha_cmd (n,) [rad]; return the pose (3,) [mm, mm, rad].

        Raises ValueError (bad command) or :class:`UnreachableMoveError`; either leaves the robot as before.
        """
        a = check_command(alpha_cmd, self.geometry.n_chains)
        # n >= 4: the equilibrium is unique, start from the linear prediction; a 3RRR has several
        # assemblies: the one nearest the previous pose (SPEC §11)
        initial = self._pose if self.geometry.n_chains == 3 else None
        rng_state = self._rng.bit_generator.state  # the noise draw comes first; a failed move must give it back
        held, direction = joint_state(self.nongeometric, a, self._last_held, self._direction)
        try:
            rest = self.nongeometric.rest_angles(a, self.geometry.dalpha, self._rng, direction)
            side = self._side.copy()
            for _ in range(4):  # a side switch can flip another link's load; settles in 1–2 passes
                g = self._with_clearance(side)
                pose = forward(g, rest - g.dalpha, initial=initial)
                torque, tension = follower_tension(g, pose, rest, self.stiffness)
                if self.nongeometric.effective_clearance_mm == 0.0:
                    break
                new = np.where(np.abs(tension) > CLEARANCE_FLOAT_FORCE, np.sign(tension), side)
                if np.array_equal(new, side):
                    break
                side = new
        except BaseException as exc:
            self._rng.bit_generator.state = rng_state  # nothing else was changed yet
            if isinstance(exc, WorkspaceError):
                raise UnreachableMoveError.of(exc) from None
            raise
        self._side, self._pose, self._torque = side, pose, torque
        if direction is not None:
            self._last_held, self._direction = held, direction
        return pose.copy()


def joint_state(
    nongeometric: NonGeometric,
    alpha_cmd: npt.NDArray[np.float64],
    last_held: npt.NDArray[np.float64] | None,
    direction: npt.NDArray[np.float64],
) -> tuple[npt.NDArray[np.float64] | None, npt.NDArray[np.float64] | None]:
    """The held command and joint directions after a move to ``alpha_cmd`` (n,) [rad]
    (``NonGeometric.joint_direction``), or (None, None) when no dead band acts (nothing to track)."""
    if not nongeometric.has_backlash:
        return None, None
    return nongeometric.joint_direction(alpha_cmd, last_held, direction)
