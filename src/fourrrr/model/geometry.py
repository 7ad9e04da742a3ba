"""Geometry of the 4RRR: nominal dimensions and the paper's 28 geometric error sources.

Conventions (SPEC §1–2): chains n = 1..4, ``beta_n = 45°, 135°, 225°, 315°``;
base joint ``O_n = L4 e(beta_n) + (dXO_n, dYO_n)``; platform joint
``C_n = M + (L3 + dL3_n) e(beta_n + dbeta_n + phi)``. The error vector is stacked per chain
in the paper's order ``[dalpha, dL1, dbeta, dL3, dXO, dYO, dL2]`` (rad, mm).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from fourrrr.errors import InputError

N_CHAINS = 4
PARAMS_PER_CHAIN = 7
N_PARAMS = N_CHAINS * PARAMS_PER_CHAIN

L1_MM = 245.00  # driving link O_n B_n [mm]
L2_MM = 242.00  # follower link B_n C_n [mm]
L3_MM = 112.00  # moving-platform circumradius [mm]
L4_MM = 400.00  # static-platform circumradius [mm]
BETA_RAD = np.pi / 4 * (2 * np.arange(1, N_CHAINS + 1) - 1)  # 45°, 135°, 225°, 315° [rad]

#: Per-chain parameter names in the paper's order (Table I, Eq. 8).
CHAIN_PARAMS: tuple[str, ...] = ("dalpha", "dL1", "dbeta", "dL3", "dXO", "dYO", "dL2")
#: Unit of each per-chain parameter.
CHAIN_UNITS: tuple[str, ...] = ("rad", "mm", "rad", "mm", "mm", "mm", "mm")
#: Names of the 28 stacked parameters, ``dalpha_1`` .. ``dL2_4`` (parameter, underscore, chain).
PARAM_NAMES: tuple[str, ...] = tuple(f"{p}_{n}" for n in range(1, N_CHAINS + 1) for p in CHAIN_PARAMS)
PARAM_UNITS: tuple[str, ...] = CHAIN_UNITS * N_CHAINS
#: True where the parameter is an angle [rad].
IS_ANGLE: npt.NDArray[np.bool_] = np.array([u == "rad" for u in PARAM_UNITS])

# Index of each parameter kind inside a chain's 7-block.
I_DALPHA, I_DL1, I_DBETA, I_DL3, I_DXO, I_DYO, I_DL2 = range(PARAMS_PER_CHAIN)
#: Indices of the four joint offsets dalpha_1..dalpha_4 in the 28-vector.
DALPHA_INDEX: npt.NDArray[np.intp] = np.arange(N_CHAINS) * PARAMS_PER_CHAIN + I_DALPHA
#: Where a pose error's phi is weighed with its x, y: as the arc it sweeps on the platform circle [mm/rad].
ORIENTATION_ARC_MM_PER_RAD = L3_MM

#: Version of the geometry definition; saved models record it and refuse a mismatch.
GEOMETRY_VERSION = 1
MAX_LENGTH_MM = 1e4  # a link or radius beyond 10 m is no planar positioner's: a file asking for one is not ours [mm]
MAX_ERROR = 1e3  # bound on any one geometric error in a file [mm or rad]: far past any calibration's

#: JSON Schema of :meth:`Geometry.to_dict` (a model file's geometry is validated against it before use).
GEOMETRY_SCHEMA: dict = {
    "type": "object",
    "required": ["version", "L1_mm", "L2_mm", "L3_mm", "L4_mm", "errors"],
    "additionalProperties": False,
    "properties": {
        "version": {"const": GEOMETRY_VERSION},
        **{f"L{k}_mm": {"type": "number", "exclusiveMinimum": 0, "maximum": MAX_LENGTH_MM} for k in range(1, 5)},
        "errors": {
            "type": "array",
            "minItems": N_PARAMS,
            "maxItems": N_PARAMS,
            "items": {"type": "number", "minimum": -MAX_ERROR, "maximum": MAX_ERROR},
        },
    },
}


def param_index(name: str) -> int:
    """Index in the 28-vector of a parameter named like ``"dalpha_3"`` or ``"dL2_4"``."""
    try:
        return PARAM_NAMES.index(name)
    except ValueError:
        raise InputError(f"unknown error parameter {name!r}; expected one of {', '.join(PARAM_NAMES)}") from None


@dataclass(frozen=True)
class Geometry:
    """A 4RRR geometry: nominal dimensions plus the 28 geometric errors.

    errors: shape (28,) [rad or mm, see ``PARAM_UNITS``], SPEC §2 order.
    """

    errors: npt.NDArray[np.float64] = field(default_factory=lambda: np.zeros(N_PARAMS))
    L1_mm: float = L1_MM
    L2_mm: float = L2_MM
    L3_mm: float = L3_MM
    L4_mm: float = L4_MM
    if TYPE_CHECKING:  # derived per-chain arrays, set in __post_init__ (not dataclass fields at run time)
        _L1: npt.NDArray[np.float64] = field(init=False)
        _L2: npt.NDArray[np.float64] = field(init=False)
        _L3: npt.NDArray[np.float64] = field(init=False)
        _beta: npt.NDArray[np.float64] = field(init=False)
        _dalpha: npt.NDArray[np.float64] = field(init=False)
        _base: npt.NDArray[np.float64] = field(init=False)

    def __post_init__(self) -> None:
        d = np.array(self.errors, dtype=np.float64, copy=True).reshape(-1)
        if d.shape != (N_PARAMS,):
            raise InputError(f"errors: expected {N_PARAMS} values (SPEC §2 order), got {d.size}")
        for name, value in zip(PARAM_NAMES, d, strict=False):
            if not np.isfinite(value):
                raise InputError(f"errors: {name} is {value}, must be finite")
        for name in ("L1_mm", "L2_mm", "L3_mm", "L4_mm"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise InputError(f"{name} must be a positive finite length, got {value}")
        d.setflags(write=False)
        object.__setattr__(self, "errors", d)
        # Derived per-chain arrays, computed once: kinematics reads them in every iteration.
        blocks = d.reshape(N_CHAINS, PARAMS_PER_CHAIN)
        o = self.L4_mm * np.stack([np.cos(BETA_RAD), np.sin(BETA_RAD)], axis=1) + blocks[:, [I_DXO, I_DYO]]
        derived = {
            "_L1": self.L1_mm + blocks[:, I_DL1],
            "_L2": self.L2_mm + blocks[:, I_DL2],
            "_L3": self.L3_mm + blocks[:, I_DL3],
            "_beta": BETA_RAD + blocks[:, I_DBETA],
            "_dalpha": blocks[:, I_DALPHA].copy(),
            "_base": o,
        }
        for name, arr in derived.items():
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        for n in range(N_CHAINS):
            for label, arr in (("L1", self.L1), ("L2", self.L2), ("L3", self.L3)):
                if arr[n] <= 0:
                    raise InputError(
                        f"chain {n + 1}: {label} + d{label}_{n + 1} = {arr[n]:.6g} mm is not a positive length"
                    )
        self._check_assembles()

    # --- construction -------------------------------------------------------------------
    @classmethod
    def nominal(cls) -> Geometry:
        """The paper's nominal robot: L1..L4 = 245, 242, 112, 400 mm, no errors."""
        return cls()

    @classmethod
    def from_errors(cls, d: npt.ArrayLike) -> Geometry:
        """Nominal dimensions with the 28 errors ``d`` (rad, mm; SPEC §2 order)."""
        return cls(errors=np.asarray(d, dtype=np.float64))

    def with_errors(self, d: npt.ArrayLike) -> Geometry:
        """Same nominal dimensions, other errors."""
        return Geometry(
            errors=np.asarray(d, dtype=np.float64),
            L1_mm=self.L1_mm,
            L2_mm=self.L2_mm,
            L3_mm=self.L3_mm,
            L4_mm=self.L4_mm,
        )

    def nominal_of(self) -> Geometry:
        """This geometry's nominal model (same dimensions, zero errors)."""
        return self.with_errors(np.zeros(N_PARAMS))

    # --- per-chain quantities (read-only, computed once) ----------------------------------
    @property
    def dalpha(self) -> npt.NDArray[np.float64]:
        """Actuated-joint zero offsets, shape (4,) [rad]."""
        return self._dalpha

    @property
    def L1(self) -> npt.NDArray[np.float64]:
        """Driving-link lengths, shape (4,) [mm]."""
        return self._L1

    @property
    def L2(self) -> npt.NDArray[np.float64]:
        """Follower-link lengths, shape (4,) [mm]."""
        return self._L2

    @property
    def L3(self) -> npt.NDArray[np.float64]:
        """Platform-joint radii, shape (4,) [mm]."""
        return self._L3

    @property
    def beta(self) -> npt.NDArray[np.float64]:
        """Platform-joint angles on the moving platform, shape (4,) [rad]."""
        return self._beta

    @property
    def base(self) -> npt.NDArray[np.float64]:
        """Base joints O_n, shape (4, 2) [mm]."""
        return self._base

    def platform_joints(self, poses: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Platform joints C_n for poses of shape (n, 3) [mm, mm, rad]; returns (n, 4, 2) [mm]."""
        p = np.atleast_2d(np.asarray(poses, dtype=np.float64))
        gamma = self.beta[None, :] + p[:, 2:3]
        return p[:, None, :2] + self.L3[None, :, None] * np.stack([np.cos(gamma), np.sin(gamma)], axis=-1)

    def _check_assembles(self) -> None:
        # Every chain must close at the home pose, or the robot cannot be built.
        c = self.platform_joints(np.zeros(3))[0]
        dist = np.linalg.norm(c - self.base, axis=1)
        for n in range(N_CHAINS):
            lo, hi = abs(self.L1[n] - self.L2[n]), self.L1[n] + self.L2[n]
            if not lo < dist[n] < hi:
                raise InputError(
                    f"chain {n + 1}: cannot assemble at home, |C{n + 1}-O{n + 1}| = {dist[n]:.3f} mm is outside "
                    f"({lo:.3f}, {hi:.3f}) mm set by L1 + dL1_{n + 1}, L2 + dL2_{n + 1}"
                )

    def describe(self) -> dict[str, float]:
        """The 28 errors by name, in their units (rad, mm)."""
        return {name: float(v) for name, v in zip(PARAM_NAMES, self.errors, strict=False)}

    def to_dict(self) -> dict:
        """JSON-ready form (for model metadata)."""
        return {
            "version": GEOMETRY_VERSION,
            "L1_mm": self.L1_mm,
            "L2_mm": self.L2_mm,
            "L3_mm": self.L3_mm,
            "L4_mm": self.L4_mm,
            "errors": [float(v) for v in self.errors],
        }

    @classmethod
    def from_dict(cls, data: dict) -> Geometry:
        """Inverse of :meth:`to_dict`; refuses another geometry version."""
        version = data.get("version")
        if version != GEOMETRY_VERSION:
            raise InputError(f"geometry version {version!r} does not match this fourrrr's version {GEOMETRY_VERSION}")
        return cls(
            errors=np.asarray(data["errors"], dtype=np.float64),
            L1_mm=float(data["L1_mm"]),
            L2_mm=float(data["L2_mm"]),
            L3_mm=float(data["L3_mm"]),
            L4_mm=float(data["L4_mm"]),
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Geometry):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return hash(tuple(self.to_dict()["errors"]) + (self.L1_mm, self.L2_mm, self.L3_mm, self.L4_mm))


def random_errors(rng: np.random.Generator, angle_sigma_rad: float, length_sigma_mm: float) -> npt.NDArray[np.float64]:
    """A Gaussian error vector: angles with sigma ``angle_sigma_rad``, lengths ``length_sigma_mm``.

    Returns shape (28,) [rad, mm].
    """
    sigma = np.where(IS_ANGLE, angle_sigma_rad, length_sigma_mm)
    return rng.normal(0.0, 1.0, N_PARAMS) * sigma
