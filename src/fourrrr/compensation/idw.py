"""Geometric compensation plus inverse-distance weighting (Eq. 13, ``f(d) = 1/d^p``, p = 3) of
the residual errors measured at the calibration poses; exact at a measured pose. The target is
pre-distorted to the fixed point ``x + e(x) = target``."""

from __future__ import annotations

import os

import numpy as np
import numpy.typing as npt

from fourrrr.calibration.identification import GEOMETRIC_IDW_METHOD, Identification
from fourrrr.compensation.base import predistort, robot_record
from fourrrr.compensation.geometric import GEOMETRIC_SCHEMA, GeometricCompensator
from fourrrr.compensation.model_files import write_model_file
from fourrrr.errors import InputError
from fourrrr.io.model_file import InstrumentRecord
from fourrrr.model.description import RobotDescription
from fourrrr.model.geometry import Geometry
from fourrrr.model.kinematics import as_batch

IDW_POWER = 3.0  # Eq. 13: f(d) = 1/d^3
MAX_IDW_POWER = 16.0  # a larger power is nearest-neighbour in all but name, and overflows d^-p [-]
MAX_PREDISTORT_ITERATIONS = 50  # a file asking more is not ours (a crafted one could hang the caller) [-]
EXACT_DISTANCE_MM = 1e-9  # closer than this a target *is* the measured pose [mm]
PREDISTORT_ITERATIONS = 3  # fixed-point passes of x = target - e(x)
# Eq. 13 sums over every point; past this many (a 48-pose campaign has 48) a query sums over its
# IDW_NEIGHBOURS nearest, as Shepard's local form does: 1/d^3 weights fall off fast, and on a
# 10^5-row campaign of the paper-no-backlash preset the far points moved an interpolated residual by 1.0 µm RMS
# (5.3 µm at most) of its 50 µm, while a dense pass over 10^5 targets would take 10^10 distances
IDW_DENSE_MAX_POINTS = 4096  # [-]
IDW_NEIGHBOURS = 256  # [-]
IDW_CHUNK_ENTRIES = 4_000_000  # distances held at once (32 MB of float64) [-]


def idw(
    points: npt.NDArray[np.float64],
    values: npt.NDArray[np.float64],
    queries: npt.NDArray[np.float64],
    orientation_mm_per_rad: float,
    power: float = IDW_POWER,
    *,
    point_groups: npt.NDArray[np.int64] | None = None,
    query_groups: npt.NDArray[np.int64] | None = None,
) -> npt.NDArray[np.float64]:
    """Inverse-distance weighting (Eq. 13): values at queries, exact at the points.

    points: (m, 3) [mm, mm, rad]; values: (m, k); queries: (n, 3). Returns (n, k). The
    distance counts phi at ``orientation_mm_per_rad`` [mm/rad] (the robot's
    ``orientation_arc_mm_per_rad``: the arc a rad of phi sweeps on its platform, 112 mm for the paper's).
    With ``point_groups`` (m,) and ``query_groups`` (n,), a query does not see the points of its own
    group (a left-out target). Over all points up to :data:`IDW_DENSE_MAX_POINTS`; beyond, over the
    :data:`IDW_NEIGHBOURS` nearest (a k-d tree: Shepard's local form, n log m instead of n m).
    """
    q = np.asarray(queries, dtype=np.float64).reshape(-1, 3)
    if len(points) > IDW_DENSE_MAX_POINTS:
        return _idw_local(points, values, q, orientation_mm_per_rad, power, point_groups, query_groups)
    out = np.empty((len(q), values.shape[1]))
    step = max(1, IDW_CHUNK_ENTRIES // max(len(points), 1))  # bounded memory: a block of queries at a time
    for lo in range(0, len(q), step):
        sl = slice(lo, lo + step)
        # Squared distances column by column: no (n, m, 3) temporary, ~3x faster for large n.
        d2 = np.subtract.outer(q[sl, 0], points[:, 0]) ** 2
        d2 += np.subtract.outer(q[sl, 1], points[:, 1]) ** 2
        d2 += (orientation_mm_per_rad * np.subtract.outer(q[sl, 2], points[:, 2])) ** 2
        hidden = None
        if point_groups is not None and query_groups is not None:
            hidden = query_groups[sl, None] == point_groups[None, :]
        out[sl] = _weighted(d2, values, power, hidden)
    return out


def _weighted(
    d2: npt.NDArray[np.float64],
    values: npt.NDArray[np.float64],
    power: float,
    hidden: npt.NDArray[np.bool_] | None,
    idx: npt.NDArray[np.int64] | None = None,
) -> npt.NDArray[np.float64]:
    """Eq. 13 from squared distances d2 (n, j) to j points each (``idx`` (n, j) their rows in ``values``,
    or all of them in order); ``hidden`` (n, j): points a query must not see."""
    exact = d2 < EXACT_DISTANCE_MM**2
    if hidden is not None:
        exact &= ~hidden
    d2 = np.maximum(d2, EXACT_DISTANCE_MM**2)
    f = 1.0 / (d2 * np.sqrt(d2)) if power == 3.0 else d2 ** (-0.5 * power)  # p = 3 without a pow()
    f[exact] = 0.0
    if hidden is not None:
        f[hidden] = 0.0
    if idx is None:
        out = (f @ values) / np.sum(f, axis=1, keepdims=True)
    else:
        out = np.einsum("nj,njk->nk", f, values[idx]) / np.sum(f, axis=1, keepdims=True)
    hit = exact.any(axis=1)
    if hit.any():
        first = np.argmax(exact[hit], axis=1)
        out[hit] = values[first if idx is None else idx[hit][np.arange(len(first)), first]]
    return out


def _idw_local(points, values, queries, arc, power, point_groups, query_groups) -> npt.NDArray[np.float64]:
    """:func:`idw` over each query's nearest points (a k-d tree on (x, y, arc φ)); a query that must not
    see its own group's points looks that many further."""
    from scipy.spatial import cKDTree

    scale = np.array([1.0, 1.0, arc])
    tree = cKDTree(points * scale)
    extra = 0
    masked = point_groups is not None and query_groups is not None
    if masked:
        extra = int(np.bincount(point_groups).max())
    k = min(len(points), IDW_NEIGHBOURS + extra)
    out = np.empty((len(queries), values.shape[1]))
    step = max(1, IDW_CHUNK_ENTRIES // (k * (2 + values.shape[1])))  # distances, indices and gathered values
    for lo in range(0, len(queries), step):
        sl = slice(lo, lo + step)
        d, idx = tree.query(queries[sl] * scale, k=k)
        hidden = None
        if masked:
            hidden = query_groups[sl, None] == point_groups[idx]
            hidden |= np.cumsum(~hidden, axis=1) > IDW_NEIGHBOURS  # the nearest IDW_NEIGHBOURS it may see
        out[sl] = _weighted(d**2, values, power, hidden, idx)
    return out


class IDWCompensator:
    """Geometric compensation plus IDW of the residual errors at the measured poses.

    points: (m, 3) measured target poses [mm, mm, rad]; residuals: (m, 3) the pose errors
    left by the geometric model there [mm, mm, rad].
    """

    kind = GEOMETRIC_IDW_METHOD

    @property
    def robot(self) -> RobotDescription:
        """The robot it commands: its geometry's."""
        return self.geometry.robot

    def __init__(
        self,
        base: GeometricCompensator,
        points: npt.ArrayLike,
        residuals: npt.ArrayLike,
        power: float = IDW_POWER,
        iterations: int = PREDISTORT_ITERATIONS,
    ):
        self.base = base
        self.points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        self.residuals = np.asarray(residuals, dtype=np.float64).reshape(-1, 3)
        if self.points.shape != self.residuals.shape or self.points.shape[0] == 0:
            raise InputError(f"points {self.points.shape} and residuals {self.residuals.shape} must be equal (m, 3)")
        self.power = float(power)
        self.iterations = int(iterations)

    @property
    def geometry(self) -> Geometry:
        return self.base.geometry

    @property
    def identification(self) -> Identification | None:
        """The identification of its geometric base (None when read from a file)."""
        return self.base.identification

    def predict_error(self, poses: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Residual error the geometric model leaves at poses (n, 3) -> (n, 3) [mm, mm, rad]."""
        p, _ = as_batch(poses, 3, "poses")
        return idw(self.points, self.residuals, p, self.geometry.orientation_arc_mm_per_rad, self.power)

    def command(self, target_poses: npt.ArrayLike) -> npt.NDArray[np.float64]:
        t, single = as_batch(target_poses, 3, "target_poses")
        x = predistort(t, self.predict_error, self.iterations)
        out = self.base.command(x)
        return out[0] if single else out

    def to_payload(self) -> dict:
        return {
            "base": self.base.to_payload(),
            "points": self.points.tolist(),
            "residuals": self.residuals.tolist(),
            "power": self.power,
            "iterations": self.iterations,
        }

    @classmethod
    def from_payload(cls, payload: dict) -> IDWCompensator:
        return cls(
            GeometricCompensator.from_payload(payload["base"]),
            payload["points"],
            payload["residuals"],
            payload["power"],
            payload["iterations"],
        )

    def save(self, path: str | os.PathLike, instrument: InstrumentRecord | None = None) -> None:
        """Write the model file; ``instrument``: the instrument it was calibrated with (default the paper's tracker)."""
        write_model_file(
            path, self.kind, self.to_payload(), robot=robot_record(self.geometry.robot), instrument=instrument
        )


def _pose_rows(max_rows: int = 10**6) -> dict:
    """JSON Schema of a list of (x_mm, y_mm, phi_rad) rows."""
    return {
        "type": "array",
        "minItems": 1,
        "maxItems": max_rows,
        "items": {"type": "array", "minItems": 3, "maxItems": 3, "items": {"type": "number"}},
    }


#: Payload schema of the ``geometric+idw`` kind.
IDW_SCHEMA: dict = {
    "type": "object",
    "required": ["base", "points", "residuals", "power", "iterations"],
    "additionalProperties": False,
    "properties": {
        "base": GEOMETRIC_SCHEMA,
        "points": _pose_rows(),
        "residuals": _pose_rows(),
        "power": {"type": "number", "exclusiveMinimum": 0, "maximum": MAX_IDW_POWER},
        "iterations": {"type": "integer", "minimum": 0, "maximum": MAX_PREDISTORT_ITERATIONS},
    },
}
