"""Bases of a function of each chain's joint angle: the model class of a per-chain joint error.

A generic half-range Fourier series over an angle span (:class:`FourierFeatures`), and the
harmonics of one period (:class:`PeriodicFeatures`: a reducer's transmission error). Both map
joint angles (..., n) [rad] to (..., n, width) and serialise to a model file's ``features``. The
re-identification (``calibration.reidentify``), the residual model and the joint-error-aware
optimal plan (``measure.plans``) share them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from fourrrr.errors import InputError

EPS_SCALE_RAD = 1e-3  # unit of the joint-error coefficients (and of the residual MLP's output) [rad]
ANGLE_MARGIN = 0.1  # the Fourier basis spans the training angle range widened by this fraction each side
ANGLE_PAD_RAD = 1e-3  # and by this much more, so that a chain whose angle never moved still has a span [rad]
# the reducer periods 360°/N a learned model looks for (and a plan is made robust over), N of this range,
# each with up to the largest of PERIOD_HARMONICS harmonics
PERIOD_COUNTS = tuple(range(2, 61))
PERIOD_HARMONICS = (1, 2)  # harmonics of one period [-]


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


@dataclass(frozen=True)
class PeriodicFeatures:
    """The harmonics of one period in each chain's joint angle: a reducer's transmission error.

    ``w = 2π / period_rad``; features ``sin(h w alpha)`` for h = 1..harmonics, then ``cos(h w alpha)``,
    shape (..., n, 2 harmonics) for joint angles alpha (..., n) [rad]. Periodic, so it continues past
    the data as the error of a rotating part does (where a half-range series can only be held).
    """

    period_rad: float
    harmonics: int

    def __post_init__(self) -> None:
        if not (math.isfinite(self.period_rad) and self.period_rad > 0):
            raise InputError(f"period_rad must be positive and finite, got {self.period_rad}")
        if int(self.harmonics) != self.harmonics or self.harmonics < 0:
            raise InputError(f"harmonics must be a non-negative integer, got {self.harmonics}")

    @classmethod
    def of_count(cls, period_count: int, harmonics: int) -> PeriodicFeatures:
        """The harmonics of the period 360°/``period_count`` (a reducer's N)."""
        return cls(2.0 * np.pi / period_count, harmonics)

    @property
    def width(self) -> int:
        return 2 * int(self.harmonics)

    def __call__(self, alpha: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        arg = np.asarray(alpha, dtype=np.float64)[..., None] * (
            (2 * np.pi / self.period_rad) * np.arange(1, int(self.harmonics) + 1)
        )
        return np.concatenate([np.sin(arg), np.cos(arg)], axis=-1)

    def to_dict(self) -> dict:
        return {
            "kind": "fourier-periodic",
            "input": "link angle alpha_cmd + dalpha of the model [rad]",
            "harmonics": int(self.harmonics),
            "period_rad": float(self.period_rad),
        }

    @classmethod
    def from_dict(cls, d: dict) -> PeriodicFeatures:
        if d.get("kind") != "fourier-periodic":
            raise InputError(f"unknown feature kind {d.get('kind')!r}")
        return cls(float(d["period_rad"]), int(d["harmonics"]))


JointFeatures = FourierFeatures | PeriodicFeatures
#: A structured model's joint-angle basis by its ``kind`` in a model file.
JOINT_FEATURES: dict[str, type[FourierFeatures] | type[PeriodicFeatures]] = {
    "fourier-half-range": FourierFeatures,
    "fourier-periodic": PeriodicFeatures,
}


def joint_error_columns(
    offset_columns: npt.NDArray[np.float64], phi: npt.NDArray[np.float64]
) -> npt.NDArray[np.float64]:
    """d pose / d c of a linear joint error ``eps_n = EPS_SCALE_RAD * Φ_n c_n``: a joint error moves
    the pose as the joint offset dalpha_n does, so its columns are the offsets' columns
    offset_columns (m, 3, n) times the basis values phi (m, n, width): shape (m, 3, n width), per
    unit of the coefficients (EPS_SCALE_RAD)."""
    cols = np.einsum("mic,mcf->micf", offset_columns, phi)
    return EPS_SCALE_RAD * cols.reshape(offset_columns.shape[0], offset_columns.shape[1], -1)
