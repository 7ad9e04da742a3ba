"""Measuring a robot: the laser tracker, plans, campaigns, the robot cell, the CSV files."""

from fourrrr.measure.campaign import CSVFormatError, LaserTracker, Measurements, dense_grid, grid_plan, optimal_plan, plan, pose_from_points, read_commands_csv, read_csv, read_targets_csv, run_campaign, varied_phi_plan, write_commands_csv, write_csv, write_targets_csv
from fourrrr.measure.cell import RobotCell, SimulatedCell, optional_attribute, restores_failed_move

__all__ = ['CSVFormatError', 'LaserTracker', 'Measurements', 'RobotCell', 'SimulatedCell', 'dense_grid', 'grid_plan', 'optimal_plan', 'optional_attribute', 'plan', 'pose_from_points', 'read_commands_csv', 'read_csv', 'read_targets_csv', 'restores_failed_move', 'run_campaign', 'varied_phi_plan', 'write_commands_csv', 'write_csv', 'write_targets_csv']
