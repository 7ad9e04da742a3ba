"""The mechanism's mathematics: robot descriptions, geometry, kinematics, error model, non-geometric errors."""

from fourrrr.model.description import (
    DEFAULT_ROBOT,
    ROBOT_FILES,
    RobotDescription,
    expect_robot,
    load_robot,
    paper_robot,
    parse_robot,
    parse_robot_toml,
    read_robot_file,
    shipped_robot,
)
from fourrrr.model.error_model import chain_weights, j1, j2, transfer_matrix
from fourrrr.model.forward import forward
from fourrrr.model.geometry import Geometry, param_index, param_names, random_errors
from fourrrr.model.kinematics import (
    ChainState,
    WorkspaceError,
    alpha_columns,
    as_batch,
    chain_state,
    inverse,
    link_jacobian,
    servo_jacobian,
    wrap_angle,
)
from fourrrr.model.nongeometric import NonGeometric

__all__ = [
    "DEFAULT_ROBOT",
    "ROBOT_FILES",
    "ChainState",
    "Geometry",
    "NonGeometric",
    "RobotDescription",
    "WorkspaceError",
    "alpha_columns",
    "as_batch",
    "chain_state",
    "chain_weights",
    "expect_robot",
    "forward",
    "inverse",
    "j1",
    "j2",
    "link_jacobian",
    "load_robot",
    "paper_robot",
    "param_index",
    "param_names",
    "parse_robot",
    "parse_robot_toml",
    "random_errors",
    "read_robot_file",
    "servo_jacobian",
    "shipped_robot",
    "transfer_matrix",
    "wrap_angle",
]
