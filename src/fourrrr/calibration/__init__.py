"""Model-based calibration of any planar n-RRR: identification, the outlier test, re-identification,
sensitivity (GESI)."""

from fourrrr.calibration.approach import approach_statement, both_sides
from fourrrr.calibration.identifiability import Identifiability
from fourrrr.calibration.identification import (
    COMPENSATION_METHODS,
    GEOMETRIC_IDW_METHOD,
    GEOMETRIC_METHOD,
    IDENTIFICATION_METHODS,
    OURS,
    PAPER,
    Identification,
    RobotLike,
    check_command_width,
    identify,
    predicted_errors,
    residual,
    robot_of,
    stacked_jacobian,
)
from fourrrr.calibration.outlier_screen import OutlierScreen
from fourrrr.calibration.outliers import outlier_threshold
from fourrrr.calibration.pose_count import (
    check_pose_count,
    identifiable_parameters,
    minimum_poses,
    plan_identifiability,
)
from fourrrr.calibration.reidentify import EPS_SCALE_RAD, JointBasis, Reidentification, reidentify
from fourrrr.calibration.screened import identify_screened, screen_outliers
from fourrrr.calibration.sensitivity import GesiResult, figures, gesi, plot_gesi, workspace_grid
from fourrrr.errors import CalibrationError, OutlierError

__all__ = [
    "approach_statement",
    "both_sides",
    "GEOMETRIC_IDW_METHOD",
    "GEOMETRIC_METHOD",
    "OURS",
    "PAPER",
    "COMPENSATION_METHODS",
    "EPS_SCALE_RAD",
    "IDENTIFICATION_METHODS",
    "CalibrationError",
    "GesiResult",
    "Identifiability",
    "Identification",
    "JointBasis",
    "OutlierError",
    "OutlierScreen",
    "Reidentification",
    "RobotLike",
    "check_command_width",
    "check_pose_count",
    "figures",
    "gesi",
    "identifiable_parameters",
    "identify",
    "identify_screened",
    "minimum_poses",
    "outlier_threshold",
    "plan_identifiability",
    "plot_gesi",
    "predicted_errors",
    "reidentify",
    "residual",
    "robot_of",
    "screen_outliers",
    "stacked_jacobian",
    "workspace_grid",
]
