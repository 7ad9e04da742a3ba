"""Geometry of a planar n-RRR: its nominal description plus the 7n geometric error sources.

Conventions (SPEC §1–2, §11): chain n has base joint ``O_n = base_n + (dXO_n, dYO_n)`` and
platform joint ``C_n = M + (r_n + dL3_n) e(b_n + dbeta_n + phi)``; its driving link has length
``L1_n + dL1_n``, its follower link ``L2_n + dL2_n``. The error vector is stacked per chain in
the paper's order ``[dalpha, dL1, dbeta, dL3, dXO, dYO, dL2]`` (rad, mm). The nominal robot
comes from a description file (:mod:`fourrrr.model.description`); the default is the paper's
4RRR (n = 4: L1..L4 = 245, 242, 112, 400 mm, beta_n = 45°, 135°, 225°, 315°).
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
import numpy.typing as npt

from fourrrr.errors import InputError
from fourrrr.model.description import (
    DEFAULT_ROBOT,
    MAX_CHAINS,
    MAX_LENGTH_MM,
    RobotDescription,
    expect_robot,
    robot_from_dict,
)

PARAMS_PER_CHAIN = 7

#: Per-chain parameter names in the paper's order (Table I, Eq. 8).
CHAIN_PARAMS: tuple[str, ...] = ("dalpha", "dL1", "dbeta", "dL3", "dXO", "dYO", "dL2")
#: Unit of each per-chain parameter.
CHAIN_UNITS: tuple[str, ...] = ("rad", "mm", "rad", "mm", "mm", "mm", "mm")

# Index of each parameter kind inside a chain's 7-block.
I_DALPHA, I_DL1, I_DBETA, I_DL3, I_DXO, I_DYO, I_DL2 = range(PARAMS_PER_CHAIN)

#: Version of the geometry definition in files: 2 records the robot description; 1 (the paper's
#: 4RRR by its four lengths) is still read.
GEOMETRY_VERSION = 2
MAX_ERROR = 1e3  # bound on any one geometric error in a file [mm or rad]: far past any calibration's

_NUMBER = {"type": "number"}
#: JSON Schema of a robot description inside a file (:func:`fourrrr.model.description.parse_robot`
#: then checks every value and the robot's assembly).
ROBOT_SCHEMA: dict = {
    "type": "object",
    "required": ["name", "chains", "workspace"],
    "additionalProperties": False,
    "properties": {
        "name": {"type": "string", "maxLength": 200},
        "chains": {
            "type": "array",
            "minItems": 3,
            "maxItems": MAX_CHAINS,
            "items": {
                "type": "object",
                "additionalProperties": False,
                "required": ["base_xy_mm", "platform_radius_mm", "platform_angle_deg", "L1_mm", "L2_mm", "mode"],
                "properties": {
                    "base_xy_mm": {"type": "array", "minItems": 2, "maxItems": 2, "items": _NUMBER},
                    "platform_radius_mm": _NUMBER,
                    "platform_angle_deg": _NUMBER,
                    "L1_mm": _NUMBER,
                    "L2_mm": _NUMBER,
                    "mode": {"enum": [1, -1]},
                    "stiffness": _NUMBER,
                },
            },
        },
        "workspace": {
            "type": "object",
            "additionalProperties": False,
            "properties": {k: _NUMBER for k in ("half_width_mm", "calibration_half_width_mm", "phi_half_range_deg")},
        },
    },
}
_ERRORS_SCHEMA = {
    "type": "array",
    "minItems": 3 * PARAMS_PER_CHAIN,
    "maxItems": MAX_CHAINS * PARAMS_PER_CHAIN,
    "items": {"type": "number", "minimum": -MAX_ERROR, "maximum": MAX_ERROR},
}
#: JSON Schema of :meth:`Geometry.to_dict` (a model file's geometry is validated against it before use).
GEOMETRY_SCHEMA: dict = {
    "oneOf": [
        {
            "type": "object",
            "required": ["version", "robot", "errors"],
            "additionalProperties": False,
            "properties": {"version": {"const": GEOMETRY_VERSION}, "robot": ROBOT_SCHEMA, "errors": _ERRORS_SCHEMA},
        },
        {
            "type": "object",
            "required": ["version", "L1_mm", "L2_mm", "L3_mm", "L4_mm", "errors"],
            "additionalProperties": False,
            "properties": {
                "version": {"const": 1},
                **{
                    f"L{k}_mm": {"type": "number", "exclusiveMinimum": 0, "maximum": MAX_LENGTH_MM} for k in range(1, 5)
                },
                "errors": _ERRORS_SCHEMA,
            },
        },
    ]
}


@functools.lru_cache(maxsize=64)
def param_names(n_chains: int) -> tuple[str, ...]:
    """Names of the 7n stacked parameters, ``dalpha_1`` .. ``dL2_n`` (parameter, underscore, chain)."""
    return tuple(f"{p}_{c}" for c in range(1, n_chains + 1) for p in CHAIN_PARAMS)


def param_units(n_chains: int) -> tuple[str, ...]:
    """Unit of each of the 7n stacked parameters (rad or mm)."""
    return CHAIN_UNITS * n_chains


def is_angle(n_chains: int) -> npt.NDArray[np.bool_]:
    """True where a stacked parameter is an angle [rad], shape (7n,)."""
    return np.array([u == "rad" for u in param_units(n_chains)])


def dalpha_index(n_chains: int) -> npt.NDArray[np.intp]:
    """Indices of the joint offsets dalpha_1..dalpha_n in the 7n-vector."""
    return np.arange(n_chains) * PARAMS_PER_CHAIN + I_DALPHA


def param_index(name: str, n_chains: int) -> int:
    """Index in the 7n-vector of a parameter named like ``"dalpha_3"`` or ``"dL2_4"``."""
    names = param_names(n_chains)
    try:
        return names.index(name)
    except ValueError:
        raise InputError(f"unknown error parameter {name!r}; expected one of {', '.join(names)}") from None


def _paper_robot_of(lengths: dict[str, Any]) -> RobotDescription:
    """A version-1 file's robot: the paper's layout with its four lengths [mm] (refused by name
    when one is not a positive length, or when the robot they give cannot be assembled)."""
    from fourrrr.model.description import parse_robot

    for key, value in lengths.items():
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and 0.0 < value <= MAX_LENGTH_MM
        if not ok:  # NaN fails the comparison too
            raise InputError(
                f"geometry version 1: {key} must be a positive length up to {MAX_LENGTH_MM:g} mm, got {value!r}"
            )
    beta = np.pi / 4 * (2 * np.arange(1, 5) - 1)
    l4 = float(lengths["L4_mm"])
    chains = [
        {
            "base_xy_mm": [float(l4 * np.cos(b)), float(l4 * np.sin(b))],
            "platform_radius_mm": float(lengths["L3_mm"]),
            "platform_angle_deg": float(np.degrees(b)),
            "L1_mm": float(lengths["L1_mm"]),
            "L2_mm": float(lengths["L2_mm"]),
            "mode": 1,
        }
        for b in beta
    ]
    robot = parse_robot({"name": "paper-4rrr", "chains": chains}, "geometry version 1")
    return DEFAULT_ROBOT if robot == DEFAULT_ROBOT else robot


@functools.lru_cache(maxsize=64)
def _chain_constants(geometry: Geometry) -> tuple[tuple[float, ...], ...]:
    g = geometry
    return tuple(
        (
            float(g.base[n, 0]),
            float(g.base[n, 1]),
            float(g.L1[n]),
            float(g.L2[n]),
            float(g.L3[n]),
            float(g.beta[n]),
            float(g.mode[n]),
        )
        for n in range(g.n_chains)
    )


class Geometry:
    """A robot's geometry: its nominal description plus the 7n geometric errors (immutable).

    errors: shape (7n,) [rad or mm, see :meth:`param_units`], SPEC §2 order.
    robot: the nominal robot (default: the paper's 4RRR).
    """

    def __init__(self, errors: npt.ArrayLike | None = None, robot: RobotDescription = DEFAULT_ROBOT) -> None:
        self.robot = expect_robot(robot, "Geometry")
        n = self.robot.n_chains
        d = np.zeros(7 * n) if errors is None else np.array(errors, dtype=np.float64, copy=True).reshape(-1)
        if d.shape != (PARAMS_PER_CHAIN * n,):
            raise InputError(
                f"errors: expected {PARAMS_PER_CHAIN * n} values for the {n} chains of {self.robot.name} "
                f"(7 per chain, SPEC §2 order), got {d.size}"
            )
        if not np.isfinite(d).all():  # one test for the usual case: a fit builds thousands of geometries
            i = int(np.flatnonzero(~np.isfinite(d))[0])
            raise InputError(f"errors: {param_names(n)[i]} is {d[i]}, must be finite")
        d.setflags(write=False)
        self.errors: npt.NDArray[np.float64] = d
        # Derived per-chain arrays, computed once: kinematics reads them in every iteration.
        blocks = d.reshape(n, PARAMS_PER_CHAIN)
        r = self.robot
        self._L1 = r.L1 + blocks[:, I_DL1]
        self._L2 = r.L2 + blocks[:, I_DL2]
        self._L3 = r.radius + blocks[:, I_DL3]
        self._beta = r.angle + blocks[:, I_DBETA]
        self._dalpha = blocks[:, I_DALPHA].copy()
        self._base = r.base + blocks[:, [I_DXO, I_DYO]]
        for arr in (self._L1, self._L2, self._L3, self._beta, self._dalpha, self._base):
            arr.setflags(write=False)
        if not (self._L1.min() > 0 and self._L2.min() > 0 and self._L3.min() > 0):
            for c in range(n):
                for label, arr in (("L1", self.L1), ("L2", self.L2), ("L3", self.L3)):
                    if arr[c] <= 0:
                        raise InputError(
                            f"chain {c + 1}: {label} + d{label}_{c + 1} = {arr[c]:.6g} mm is not a positive length"
                        )
        self._check_assembles()

    # --- construction -------------------------------------------------------------------
    @classmethod
    def nominal(cls, robot: RobotDescription = DEFAULT_ROBOT) -> Geometry:
        """A robot's nominal geometry, no errors (default: the paper's 4RRR)."""
        return cls(robot=robot)

    @classmethod
    def from_errors(cls, d: npt.ArrayLike, robot: RobotDescription = DEFAULT_ROBOT) -> Geometry:
        """The robot's nominal geometry (default the paper's) with the 7n errors ``d`` (rad, mm)."""
        return cls(errors=np.asarray(d, dtype=np.float64), robot=robot)

    def with_errors(self, d: npt.ArrayLike) -> Geometry:
        """Same robot, other errors."""
        return Geometry(errors=np.asarray(d, dtype=np.float64), robot=self.robot)

    def nominal_of(self) -> Geometry:
        """This geometry's nominal model (same robot, zero errors)."""
        return Geometry(robot=self.robot)

    def chain_constants(self) -> tuple[tuple[float, ...], ...]:
        """Per chain (XO, YO, L1, L2, L3, beta, working mode) as plain floats [mm, rad, -]: what the
        scalar loops of the kinematics and the simulator read (cached per geometry)."""
        return _chain_constants(self)

    # --- sizes and names ----------------------------------------------------------------
    @property
    def n_chains(self) -> int:
        return self.robot.n_chains

    @property
    def n_params(self) -> int:
        """7 per chain."""
        return PARAMS_PER_CHAIN * self.robot.n_chains

    @property
    def param_names(self) -> tuple[str, ...]:
        return param_names(self.robot.n_chains)

    @property
    def param_units(self) -> tuple[str, ...]:
        return param_units(self.robot.n_chains)

    @property
    def is_angle(self) -> npt.NDArray[np.bool_]:
        return is_angle(self.robot.n_chains)

    @property
    def dalpha_index(self) -> npt.NDArray[np.intp]:
        return dalpha_index(self.robot.n_chains)

    @property
    def orientation_arc_mm_per_rad(self) -> float:
        """phi weighed as the arc it sweeps on the platform circle [mm/rad] (the robot's mean radius)."""
        return self.robot.orientation_arc_mm_per_rad

    @property
    def mode(self) -> npt.NDArray[np.float64]:
        """Working mode of each chain, shape (n,) [+1 or -1]."""
        return self.robot.mode

    @property
    def stiffness(self) -> npt.NDArray[np.float64]:
        """Relative servo stiffness of each chain, shape (n,) [-]."""
        return self.robot.stiffness

    # --- per-chain quantities (read-only, computed once) ----------------------------------
    @property
    def dalpha(self) -> npt.NDArray[np.float64]:
        """Actuated-joint zero offsets, shape (n,) [rad]."""
        return self._dalpha

    @property
    def L1(self) -> npt.NDArray[np.float64]:
        """Driving-link lengths, shape (n,) [mm]."""
        return self._L1

    @property
    def L2(self) -> npt.NDArray[np.float64]:
        """Follower-link lengths, shape (n,) [mm]."""
        return self._L2

    @property
    def L3(self) -> npt.NDArray[np.float64]:
        """Platform-joint radii, shape (n,) [mm]."""
        return self._L3

    @property
    def beta(self) -> npt.NDArray[np.float64]:
        """Platform-joint angles on the moving platform, shape (n,) [rad]."""
        return self._beta

    @property
    def base(self) -> npt.NDArray[np.float64]:
        """Base joints O_n, shape (n, 2) [mm]."""
        return self._base

    def platform_joints(self, poses: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Platform joints C_n for poses of shape (m, 3) [mm, mm, rad]; returns (m, n, 2) [mm]."""
        p = np.atleast_2d(np.asarray(poses, dtype=np.float64))
        gamma = self.beta[None, :] + p[:, 2:3]
        c = np.empty((*gamma.shape, 2))  # filled by column: np.stack costs more than the arithmetic of a few rows
        c[..., 0] = p[:, 0:1] + self.L3 * np.cos(gamma)
        c[..., 1] = p[:, 1:2] + self.L3 * np.sin(gamma)
        return c

    def _check_assembles(self) -> None:
        # Every chain must close at the home pose, or the robot cannot be built.
        d = self.platform_joints(np.zeros(3))[0] - self.base
        dist = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1])  # np.linalg.norm's sum, without its overhead
        if ((np.abs(self.L1 - self.L2) < dist) & (dist < self.L1 + self.L2)).all():
            return
        for n in range(self.n_chains):
            lo, hi = abs(self.L1[n] - self.L2[n]), self.L1[n] + self.L2[n]
            if not lo < dist[n] < hi:
                raise InputError(
                    f"chain {n + 1}: cannot assemble at home, |C{n + 1}-O{n + 1}| = {dist[n]:.3f} mm is outside "
                    f"({lo:.3f}, {hi:.3f}) mm set by L1 + dL1_{n + 1}, L2 + dL2_{n + 1}"
                )

    def describe(self) -> dict[str, float]:
        """The 7n errors by name, in their units (rad, mm)."""
        return {name: float(v) for name, v in zip(self.param_names, self.errors, strict=True)}

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (for model metadata): the robot description and the errors."""
        return {
            "version": GEOMETRY_VERSION,
            "robot": self.robot.to_dict(),
            "errors": [float(v) for v in self.errors],
        }

    @classmethod
    def from_dict(cls, data: dict) -> Geometry:
        """Inverse of :meth:`to_dict`; reads version 1 (the paper's 4RRR by its four lengths) too."""
        version = data.get("version")
        if version == 1:
            missing = [k for k in ("L1_mm", "L2_mm", "L3_mm", "L4_mm") if k not in data]
            if missing:
                raise InputError(f"geometry version 1: missing key {missing[0]!r}")
            lengths = {k: data[k] for k in ("L1_mm", "L2_mm", "L3_mm", "L4_mm")}
            return cls(errors=np.asarray(data["errors"], dtype=np.float64), robot=_paper_robot_of(lengths))
        if version != GEOMETRY_VERSION:
            raise InputError(f"geometry version {version!r} does not match this fourrrr's version {GEOMETRY_VERSION}")
        return cls(errors=np.asarray(data["errors"], dtype=np.float64), robot=robot_from_dict(data["robot"]))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Geometry):
            return NotImplemented
        return self.robot == other.robot and bool(np.array_equal(self.errors, other.errors))

    def __hash__(self) -> int:
        return hash((self.robot.sha256, self.errors.tobytes()))

    def __repr__(self) -> str:
        return f"Geometry({self.robot.name}, |errors|max = {np.max(np.abs(self.errors)):.3g})"

    def __reduce__(self) -> tuple:
        return (Geometry, (self.errors, self.robot))


def random_errors(
    rng: np.random.Generator, angle_sigma_rad: float, length_sigma_mm: float, n_chains: int
) -> npt.NDArray[np.float64]:
    """A Gaussian error vector: angles with sigma ``angle_sigma_rad``, lengths ``length_sigma_mm``.

    Returns shape (7 n_chains,) [rad, mm].
    """
    sigma = np.where(is_angle(n_chains), angle_sigma_rad, length_sigma_mm)
    return rng.normal(0.0, 1.0, PARAMS_PER_CHAIN * n_chains) * sigma
