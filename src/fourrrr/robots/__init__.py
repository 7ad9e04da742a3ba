"""Robots: the analytic equilibrium, the pymunk rigid-body simulator, the presets."""

from fourrrr.errors import MoveError, SimulationError, UnreachableMoveError
from fourrrr.robots.analytic import (
    AnalyticRobot,
    Robot,
    SettledState,
    check_command,
    follower_tension,
)
from fourrrr.robots.presets import (
    BACKENDS,
    NO_BACKLASH_PRESET,
    PAPER_PRESET,
    PRESETS,
    Preset,
    RobotSpec,
    make_robot,
    preset_geometry,
    robot_spec,
)
from fourrrr.robots.pymunk_robot import PymunkRobot, SettleInfo

__all__ = [
    "BACKENDS",
    "NO_BACKLASH_PRESET",
    "PAPER_PRESET",
    "PRESETS",
    "AnalyticRobot",
    "MoveError",
    "Preset",
    "PymunkRobot",
    "Robot",
    "RobotSpec",
    "SettleInfo",
    "SettledState",
    "SimulationError",
    "UnreachableMoveError",
    "check_command",
    "follower_tension",
    "make_robot",
    "preset_geometry",
    "robot_spec",
]
