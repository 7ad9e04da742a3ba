"""The robot cell: a robot plus the laser tracker that measures it, as one small interface.

Whatever drives an n-RRR (the paper's 4RRR, a 3RRR, ...) and measures it (the simulator, or a lab's servo driver and tracker
software) stands behind :class:`RobotCell`, so code written against it (the Gymnasium env
``fourrrr_env``, campaign scripts) runs unchanged on a real robot:

- ``move(alpha_cmd) -> (m1, m2)``: command the n servos (encoder angles, shape (n,)
  [rad]), wait until the robot has settled, measure the two tracker points O1', O2'
  (each shape (2,) [mm], SPEC §6); the pose follows by Eq. 12
  (:func:`fourrrr.measure.campaign.pose_from_points`).
- ``reset(seed)``: bring the cell to its start (home) state and restart its random streams.
  A real cell may ignore the seed.

A move that fails raises. A cell that is then exactly as before the call (its next move gives
what it would have given) says so with ``restores_failed_move = True``
(:func:`restores_failed_move` reads it); the env (``fourrrr_env``) then keeps its episode,
otherwise it demands a reset. A real robot stopped by a fault is wherever the fault left it:
it says nothing, and that is the safe default. :class:`SimulatedCell` restores when its robot
does (``fourrrr.robots.analytic.MoveError``: both simulated robots do).

Optional attributes, which a real cell may lack (absent, or ``None``):

- ``true_pose``: where the platform really is after the last move (3,) [mm, mm, rad];
- ``servo_torques_Nm``: the servo torques after the last move (n,) [N·m];
- ``geometry``: the true :class:`fourrrr.Geometry` (for drawing the mechanism).

:func:`optional_attribute` reads one of them as a float array, or ``None`` when the cell
does not offer it. :class:`SimulatedCell` is the simulator's cell: any
:class:`fourrrr.robots.analytic.Robot` plus a :class:`fourrrr.measure.campaign.LaserTracker`.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from fourrrr.errors import InputError
from fourrrr.measure.tracker import LaserTracker
from fourrrr.model.description import DEFAULT_ROBOT, RobotDescription
from fourrrr.model.geometry import Geometry
from fourrrr.robots.analytic import Robot, check_command
from fourrrr.robots.thermal import ThermalDrift

FloatArray = npt.NDArray[np.float64]


@runtime_checkable
class RobotCell(Protocol):
    """An n-RRR and its laser tracker: command, settle, measure.

    Required: :meth:`move` and :meth:`reset`. Optional (see the module doc): ``true_pose``
    (3,) [mm, mm, rad], ``servo_torques_Nm`` (n,) [N·m], ``geometry``.
    """

    def move(self, alpha_cmd: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Drive to encoder angles alpha_cmd (n,) [rad], settle, measure; return (m1, m2), each (2,) [mm]."""
        ...

    def reset(self, seed: int | None = None) -> None:
        """Return to the start state (robot at home) and restart the random streams from ``seed``."""
        ...


def restores_failed_move(cell: object) -> bool:
    """Whether ``cell`` (or a robot) is left exactly as before a ``move`` that raised: its
    ``restores_failed_move`` is True. False when it has none (a real robot's safe default)."""
    try:
        return getattr(cell, "restores_failed_move", False) is True
    except (AttributeError, NotImplementedError):
        return False


def optional_attribute(cell: object, name: str, shape: tuple[int, ...]) -> FloatArray | None:
    """A cell's optional attribute ``name`` as a float array of ``shape``, or None if it has none.

    A cell that raises ``AttributeError`` or ``NotImplementedError`` for it, or returns None,
    has none. A value of another shape is an error (a broken driver, not a missing feature).
    """
    try:
        value = getattr(cell, name)
    except (AttributeError, NotImplementedError):
        return None
    if value is None:
        return None
    a = np.array(value, dtype=np.float64)
    if a.shape != shape:
        raise InputError(f"{type(cell).__name__}.{name}: expected shape {shape}, got {a.shape}")
    return a


class SimulatedCell:
    """A simulated cell: any :class:`fourrrr.robots.analytic.Robot` measured by a :class:`LaserTracker`.

    robot: e.g. :class:`fourrrr.robots.pymunk_robot.PymunkRobot` or :class:`fourrrr.robots.analytic.AnalyticRobot`
    (``fourrrr.robots.presets.make_robot``). tracker: default a tracker with the paper's noise.

    ``reset(seed)`` reseeds the robot (servo noise, fresh world at home) and the tracker from
    two independent streams spawned from ``seed``; the same seed and the same commands give
    bit-identical measurements. A move the robot refuses measures nothing (the tracker's
    stream is not touched), so the cell restores a failed move when its robot does.

    ``drift``: a :class:`fourrrr.robots.thermal.ThermalDrift` (None: a robot that does not change): each
    move's settled pose is moved by the thermal expansion of the moment, then its time passes. The drift
    is the hall's and the robot's, not an episode's: ``reset`` leaves it as it is (its own ``reseed``
    starts a new history); ``drift_shift`` is what it did to the last move (the oracle's knowledge).
    """

    def __init__(self, robot: Robot, tracker: LaserTracker | None = None, drift: ThermalDrift | None = None):
        for method in ("move", "reseed"):
            if not callable(getattr(robot, method, None)):
                raise TypeError(
                    f"robot: expected a fourrrr.robots.analytic.Robot (with .{method}()), got {type(robot).__name__}"
                )
        self.robot = robot
        self.tracker = tracker if tracker is not None else LaserTracker()
        self.drift = drift
        self._true_pose: FloatArray | None = None
        self.drift_shift = np.zeros(3)  # the last move's thermal shift (δx [mm], δy [mm], δφ [rad])

    def reset(self, seed: int | None = None) -> None:
        robot_stream, tracker_stream = np.random.SeedSequence(seed).spawn(2)
        self.robot.reseed(int(robot_stream.generate_state(1, np.uint64)[0] >> np.uint64(1)))
        self.tracker.reseed(tracker_stream)
        self._true_pose = None

    def move(self, alpha_cmd: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        a = check_command(alpha_cmd, self.robot.geometry.n_chains)
        pose = np.asarray(self.robot.move(a), dtype=np.float64)
        if self.drift is not None:
            self.drift_shift = self.drift.pose_shift(self.robot.geometry, pose)
            pose = pose + self.drift_shift
            self.drift.advance()
        self._true_pose = pose.copy()
        return self.tracker.measure(pose)

    @property
    def restores_failed_move(self) -> bool:
        """True when the robot restores a failed move (see the module doc)."""
        return restores_failed_move(self.robot)

    @property
    def true_pose(self) -> FloatArray | None:
        """Settled pose after the last move (3,) [mm, mm, rad]; None before the first move."""
        return None if self._true_pose is None else self._true_pose.copy()

    @property
    def servo_torques_Nm(self) -> FloatArray | None:
        """The robot's servo torques after the last move (n,) [N·m]; None before the first move."""
        if self._true_pose is None:
            return None
        return np.array(self.robot.servo_torques_Nm, dtype=np.float64)

    @property
    def geometry(self) -> Geometry:
        """The robot's true geometry."""
        return self.robot.geometry


def simulated_cell(
    preset: str,
    backend: str,
    *,
    robot_seed: int | None = None,
    geometry: Geometry | None = None,
    nongeometric: bool = True,
    tracker_noise: bool = True,
    robot: RobotDescription = DEFAULT_ROBOT,
    tracker: Any = None,
) -> SimulatedCell:
    """A simulated cell: the preset's robot on ``robot`` (default the paper's; ``robot_seed``: robot k
    of the preset's kind; ``geometry``: this true geometry instead), its non-geometric errors unless
    switched off, a laser tracker (ideal without ``tracker_noise``), or ``tracker`` (e.g. a
    :class:`~fourrrr.measure.setup.SimulatedInstrument` in its setup: the cell then reads in its frame)."""
    import dataclasses

    from fourrrr.model.nongeometric import NonGeometric
    from fourrrr.robots.presets import BACKENDS, robot_spec

    spec = robot_spec(preset, robot_seed, robot=robot)
    if geometry is not None:
        spec = dataclasses.replace(spec, geometry=geometry)
    ng = spec.nongeometric if nongeometric else NonGeometric.off()
    if tracker is None:
        tracker = LaserTracker() if tracker_noise else LaserTracker.ideal()
    return SimulatedCell(BACKENDS[backend](spec, ng, 0), tracker)
