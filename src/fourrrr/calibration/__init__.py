"""Model-based calibration: identification and sensitivity (GESI)."""

from fourrrr.calibration.identification import CalibrationError, Identifiability, Identification, OutlierError, OutlierScreen, calibrate, check_pose_count, design_blocks, identifiable_parameters, identify, minimum_poses, observability_o1, outlier_threshold, parameter_scale, predicted_errors, residual, row_weights, screen_outliers, select_poses, stacked_jacobian
from fourrrr.calibration.sensitivity import GesiResult, figures, gesi, plot_gesi, workspace_grid

__all__ = ['CalibrationError', 'GesiResult', 'Identifiability', 'Identification', 'OutlierError', 'OutlierScreen', 'calibrate', 'check_pose_count', 'design_blocks', 'figures', 'gesi', 'identifiable_parameters', 'identify', 'minimum_poses', 'observability_o1', 'outlier_threshold', 'parameter_scale', 'plot_gesi', 'predicted_errors', 'residual', 'row_weights', 'screen_outliers', 'select_poses', 'stacked_jacobian', 'workspace_grid']
