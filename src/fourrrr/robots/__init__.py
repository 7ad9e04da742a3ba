"""Robots: the analytic equilibrium, the pymunk rigid-body simulator, the presets."""

from fourrrr.robots.analytic import AnalyticRobot, MoveError, Robot, SettledState, UnreachableMoveError, check_command, follower_tension
from fourrrr.robots.presets import RobotSpec, make_robot, robot_spec
from fourrrr.robots.pymunk_robot import PymunkRobot, SettleInfo, SimulationError

__all__ = ['AnalyticRobot', 'MoveError', 'PymunkRobot', 'Robot', 'RobotSpec', 'SettleInfo', 'SettledState', 'SimulationError', 'UnreachableMoveError', 'check_command', 'follower_tension', 'make_robot', 'robot_spec']
