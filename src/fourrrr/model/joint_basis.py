"""Bases of a function of each chain's joint angle: the model class of a per-chain joint error.

A generic half-range Fourier series over an angle span (:class:`FourierFeatures`), and the
harmonics of one period (:class:`PeriodicFeatures`: a reducer's transmission error). Both map
joint angles (..., n) [rad] to (..., n, width) and serialise to a model file's ``features``. The
re-identification (``calibration.reidentify``), the residual model and the joint-error-aware
optimal plan (``measure.plans``) share them.

:class:`DirectedFeatures` adds to either a column of each joint's approach direction
(:func:`approach_direction`): a reducer's dead band, a step at the angle the joint came from that
no function of the angle alone can represent (issue 27).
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
# a commanded move of at most this much is no move (a 20-bit encoder count is 6e-6 rad): its direction is 0
DIRECTION_TOL_RAD = 1e-9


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

    def __call__(
        self, alpha: npt.NDArray[np.float64], direction: npt.NDArray[np.float64] | None = None
    ) -> npt.NDArray[np.float64]:
        """Basis values (..., n, width); ``direction`` is ignored (a function of the angle alone)."""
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

    def __call__(
        self, alpha: npt.NDArray[np.float64], direction: npt.NDArray[np.float64] | None = None
    ) -> npt.NDArray[np.float64]:
        """Basis values (..., n, width); ``direction`` is ignored (a function of the angle alone)."""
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


AngleFeatures = FourierFeatures | PeriodicFeatures


@dataclass(frozen=True)
class DirectedFeatures:
    """A basis of the joint angle plus each joint's approach direction: a reducer's backlash.

    Columns: ``base``'s, then ``s_n`` in {-1, 0, +1} (:func:`approach_direction`), so the linear joint
    error is ``eps_n = Φ_n(alpha_n) c_n + b_n s_n``. A dead band of full width w leaves the output
    w/2 behind the command on the side the joint came from, so ``b_n = -w_n / 2`` (in units of
    EPS_SCALE_RAD): a step at the angle the joint approached from, which a function of the angle
    alone cannot be. The step is ideal (any move traverses the whole band), as the simulator's is.
    """

    base: AngleFeatures

    @property
    def width(self) -> int:
        return self.base.width + 1

    def __call__(
        self, alpha: npt.NDArray[np.float64], direction: npt.NDArray[np.float64] | None = None
    ) -> npt.NDArray[np.float64]:
        """Basis values (..., n, width) at angles alpha (..., n) [rad] reached in ``direction`` (..., n)."""
        if direction is None:
            raise InputError(
                "a direction-dependent joint basis needs each joint's approach direction (approach_direction)"
            )
        alpha = np.asarray(alpha, dtype=np.float64)
        s = np.broadcast_to(np.asarray(direction, dtype=np.float64), alpha.shape)
        return np.concatenate([self.base(alpha), s[..., None]], axis=-1)

    def to_dict(self) -> dict:
        return {**self.base.to_dict(), DIRECTION_KEY: DIRECTION_TEXT}

    @classmethod
    def from_dict(cls, d: dict) -> DirectedFeatures:
        if d.get(DIRECTION_KEY) != DIRECTION_TEXT:
            raise InputError(f"features: {DIRECTION_KEY} must read {DIRECTION_TEXT!r}")
        base = {k: v for k, v in d.items() if k != DIRECTION_KEY}
        kind = str(base.get("kind"))
        if kind not in JOINT_FEATURES:
            raise InputError(f"unknown feature kind {kind!r}")
        return cls(JOINT_FEATURES[kind].from_dict(base))


# a model file's features carry this key when the basis has the direction column (its text says what it is)
DIRECTION_KEY = "direction_column"
DIRECTION_TEXT = (
    "s_n = sign of the joint's last commanded move (+1 up, -1 down, 0 none), after the angle columns: backlash"
)

JointFeatures = FourierFeatures | PeriodicFeatures | DirectedFeatures
#: A structured model's joint-angle basis by its ``kind`` in a model file (a ``direction_column`` key
#: wraps it in :class:`DirectedFeatures`).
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


def features_from_dict(d: dict) -> JointFeatures:
    """A model file's ``features`` (structured variant) as its basis."""
    if DIRECTION_KEY in d:
        return DirectedFeatures.from_dict(d)
    kind = str(d.get("kind"))
    if kind not in JOINT_FEATURES:
        raise InputError(f"unknown feature kind {kind!r}")
    return JOINT_FEATURES[kind].from_dict(d)


def is_directed(features: object) -> bool:
    """Whether a basis has the approach-direction column (its values need the direction)."""
    return isinstance(features, DirectedFeatures)


def approach_direction(
    alpha_cmd: npt.ArrayLike, alpha_from: npt.ArrayLike, tol_rad: float = DIRECTION_TOL_RAD
) -> npt.NDArray[np.float64]:
    """Each joint's direction of motion on the move from ``alpha_from`` to ``alpha_cmd`` (both (..., n)
    [rad], broadcast): +1 up, -1 down, 0 where the command changed by no more than ``tol_rad`` (the
    joint keeps the side it had, which a model of this move alone does not know: centred)."""
    d = np.asarray(alpha_cmd, dtype=np.float64) - np.asarray(alpha_from, dtype=np.float64)
    return np.where(d > tol_rad, 1.0, np.where(d < -tol_rad, -1.0, 0.0))
