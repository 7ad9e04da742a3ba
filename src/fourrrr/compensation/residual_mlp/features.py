"""Inputs of the residual MLP: a Fourier basis of each chain's joint angle (structured variant),
the normalised pose (pose variant), and the joint-offset columns that carry a joint error to the pose."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from fourrrr.errors import InputError
from fourrrr.model.error_model import transfer_matrix
from fourrrr.model.geometry import Geometry
from fourrrr.model.kinematics import chain_state

ANGLE_MARGIN = 0.1  # the Fourier basis spans the training angle range widened by this fraction each side
ANGLE_PAD_RAD = 1e-3  # and by this much more, so that a chain whose angle never moved still has a span [rad]


@dataclass(frozen=True)
class FourierFeatures:
    """Generic half-range Fourier basis of each chain's joint angle.

    ``u = (alpha - lo_n) / (hi_n - lo_n)``; features ``sin(pi k u), cos(pi k u)``, k = 1..harmonics,
    shape (..., n, 2 harmonics) for n chains. lo, hi: (n,) [rad], from the training angles.
    """

    harmonics: int
    lo: tuple[float, ...]
    hi: tuple[float, ...]

    @classmethod
    def from_angles(cls, alpha: npt.NDArray[np.float64], harmonics: int) -> FourierFeatures:
        lo, hi = alpha.min(axis=0), alpha.max(axis=0)
        pad = ANGLE_MARGIN * (hi - lo) + ANGLE_PAD_RAD
        return cls(int(harmonics), tuple(float(v) for v in lo - pad), tuple(float(v) for v in hi + pad))

    @property
    def width(self) -> int:
        return 2 * self.harmonics

    def __call__(self, alpha: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        lo, hi = np.asarray(self.lo), np.asarray(self.hi)
        # outside the (padded) training span the basis is held at its edge value: a half-range
        # Fourier series continued past its interval is arbitrary, not an extrapolation
        u = np.clip((alpha - lo) / (hi - lo), 0.0, 1.0)
        w = np.pi * np.arange(1, self.harmonics + 1)
        return np.concatenate([np.sin(w * u[..., None]), np.cos(w * u[..., None])], axis=-1)

    def to_dict(self) -> dict:
        return {
            "kind": "fourier-half-range",
            "input": "link angle alpha_cmd + dalpha of the model [rad]",
            "harmonics": self.harmonics,
            "lo_rad": list(self.lo),
            "hi_rad": list(self.hi),
        }

    @classmethod
    def from_dict(cls, d: dict) -> FourierFeatures:
        if d.get("kind") != "fourier-half-range":
            raise InputError(f"unknown feature kind {d.get('kind')!r}")
        return cls(int(d["harmonics"]), tuple(map(float, d["lo_rad"])), tuple(map(float, d["hi_rad"])))


def link_angles(model: Geometry, poses: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """The model's link angles alpha_n at poses (m, 3): shape (m, n) [rad], n chains."""
    return chain_state(model, poses).alpha


def dalpha_transfer(model: Geometry, poses: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Je_W columns of the n joint offsets at poses (m, 3): shape (m, 3, n) [mm/rad, rad/rad]."""
    return transfer_matrix(model, poses, weighted=True)[:, :, model.dalpha_index]


def pose_in_scale_mm(model: Geometry) -> float:
    """What the pose variant divides its inputs by: the robot's calibration half width [mm] (60 for the paper's)."""
    return float(model.robot.workspace.calibration_half_width_mm)


def pose_inputs(poses: npt.NDArray[np.float64], model: Geometry) -> npt.NDArray[np.float64]:
    """Normalised pose inputs of the pose variant: (x, y, r phi) / :func:`pose_in_scale_mm`, shape (m, 3),
    r the robot's ``orientation_arc_mm_per_rad``."""
    arc = model.orientation_arc_mm_per_rad
    return np.column_stack([poses[:, 0], poses[:, 1], poses[:, 2] * arc]) / pose_in_scale_mm(model)
