"""The mechanism's mathematics: geometry, kinematics, error model, non-geometric errors."""

from fourrrr.model.error_model import chain_weights, j1, j2, transfer_matrix
from fourrrr.model.forward import forward
from fourrrr.model.geometry import Geometry, param_index, random_errors
from fourrrr.model.kinematics import (
    ChainState,
    WorkspaceError,
    as_batch,
    chain_state,
    inverse,
    link_jacobian,
    servo_jacobian,
    wrap_angle,
)
from fourrrr.model.nongeometric import NonGeometric

__all__ = [
    "ChainState",
    "Geometry",
    "NonGeometric",
    "WorkspaceError",
    "as_batch",
    "chain_state",
    "chain_weights",
    "forward",
    "inverse",
    "j1",
    "j2",
    "link_jacobian",
    "param_index",
    "random_errors",
    "servo_jacobian",
    "transfer_matrix",
    "wrap_angle",
]
