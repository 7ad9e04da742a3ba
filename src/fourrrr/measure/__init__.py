"""Measurement: the laser tracker, plans, optimal design, campaigns, CSV files and the robot cell."""

from fourrrr.errors import CSVFormatError
from fourrrr.measure.tracker import TRACKER_OFFSET_MM, TRACKER_SIGMA_X_MM, TRACKER_SIGMA_Y_MM, LaserTracker, pose_from_points
from fourrrr.measure.design import ANGLE_SCALE_MM, FIT_WEIGHT_PHI_RAD, FIT_WEIGHT_SIGMA_MM, RANK_RTOL_WEIGHTED, design_blocks, observability_o1, parameter_scale, row_weights, select_poses
from fourrrr.measure.plans import CALIBRATION_PLAN, DENSE_GRID_SIDE, PLAN_GRID_SIDE, PLAN_HALF_WIDTH_MM, PLAN_POSES, PLANS, VARIED_PHI_DEG, TEST_POINT_NAMES, TEST_POINTS, dense_grid, grid_plan, optimal_plan, plan, varied_phi_plan
from fourrrr.measure.campaign import Measurements, run_campaign
from fourrrr.measure.files import COMMAND_COLUMNS, MEASUREMENT_COLUMNS, TARGET_COLUMNS, read_commands_csv, read_csv, read_targets_csv, write_commands_csv, write_csv, write_targets_csv
from fourrrr.measure.cell import RobotCell, SimulatedCell, optional_attribute, restores_failed_move

__all__ = ['ANGLE_SCALE_MM', 'CALIBRATION_PLAN', 'COMMAND_COLUMNS', 'CSVFormatError', 'DENSE_GRID_SIDE', 'PLAN_GRID_SIDE', 'PLAN_HALF_WIDTH_MM', 'PLAN_POSES', 'VARIED_PHI_DEG', 'FIT_WEIGHT_PHI_RAD', 'FIT_WEIGHT_SIGMA_MM', 'LaserTracker', 'MEASUREMENT_COLUMNS', 'Measurements', 'PLANS', 'RANK_RTOL_WEIGHTED', 'RobotCell', 'SimulatedCell', 'TARGET_COLUMNS', 'TEST_POINTS', 'TEST_POINT_NAMES', 'TRACKER_OFFSET_MM', 'TRACKER_SIGMA_X_MM', 'TRACKER_SIGMA_Y_MM', 'dense_grid', 'design_blocks', 'grid_plan', 'observability_o1', 'optimal_plan', 'optional_attribute', 'parameter_scale', 'plan', 'pose_from_points', 'read_commands_csv', 'read_csv', 'read_targets_csv', 'restores_failed_move', 'row_weights', 'run_campaign', 'select_poses', 'varied_phi_plan', 'write_commands_csv', 'write_csv', 'write_targets_csv']
