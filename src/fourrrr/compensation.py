"""Compensators: target poses in, joint commands out (SPEC §8).

Every compensator has ``command(target_poses) -> alpha_cmd`` and saves to / loads from one
file. Compensation acts in joint space: the inverse kinematics of the calibrated model,
for a target pre-distorted by the error still predicted there.

- :class:`GeometricCompensator`: inverse kinematics of a (calibrated) geometry;
- :class:`IDWCompensator`: the geometric one plus inverse-distance weighting (Eq. 13,
  ``f(d) = 1/d^p``, p = 3) of the residual errors measured at the calibration poses; exact
  at a measured pose. The target is pre-distorted to the fixed point ``x + e(x) = target``.

Files are JSON with a SHA-256 of their content and the geometry version; a corrupt file
or one made for another geometry version is refused with a clear message.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any, Callable, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from fourrrr.fileio import atomic_write_bytes
from fourrrr.geometry import GEOMETRY_VERSION, Geometry
from fourrrr.kinematics import as_batch, inverse

FILE_FORMAT = "fourrrr-compensator"
FILE_FORMAT_VERSION = 1
IDW_POWER = 3.0  # Eq. 13: f(d) = 1/d^3
ORIENTATION_SCALE_MM = 112.0  # IDW distance: 1 rad of phi counts as L3 mm of travel [mm/rad]
EXACT_DISTANCE_MM = 1e-9  # closer than this a target *is* the measured pose [mm]
PREDISTORT_ITERATIONS = 3  # fixed-point passes of x = target - e(x)


class ModelFileError(ValueError):
    """A compensator file that cannot be used: corrupt, of another kind or another geometry version."""


@runtime_checkable
class Compensator(Protocol):
    """Targets in, encoder commands out."""

    kind: str

    def command(self, target_poses: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Commands for targets (3,) or (n, 3) [mm, mm, rad] -> (4,) or (n, 4) [rad]."""
        ...

    def save(self, path: str | os.PathLike) -> None:
        ...


def _digest(payload: dict) -> str:
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()


def write_model_file(path: str | os.PathLike, kind: str, payload: dict) -> None:
    """Save a compensator's JSON payload with format, versions and checksum."""
    doc = {"format": FILE_FORMAT, "format_version": FILE_FORMAT_VERSION, "geometry_version": GEOMETRY_VERSION,
           "kind": kind, "payload": payload, "sha256": _digest(payload)}
    atomic_write_bytes(path, json.dumps(doc, indent=1).encode())


def read_model_file(path: str | os.PathLike, kind: str | None = None) -> tuple[str, dict]:
    """Read and verify a compensator file; returns (kind, payload). With ``kind``, a file of another
    kind is refused."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise ModelFileError(f"{path}: no such model file") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ModelFileError(f"{path}: not a fourrrr model file (corrupt or not JSON: {exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != FILE_FORMAT:
        raise ModelFileError(f"{path}: not a fourrrr compensator file (format field is {doc.get('format')!r})"
                             if isinstance(doc, dict) else f"{path}: not a fourrrr compensator file")
    if doc.get("format_version") != FILE_FORMAT_VERSION:
        raise ModelFileError(f"{path}: file format version {doc.get('format_version')!r}, this fourrrr reads "
                             f"{FILE_FORMAT_VERSION}")
    if doc.get("geometry_version") != GEOMETRY_VERSION:
        raise ModelFileError(f"{path}: made for geometry version {doc.get('geometry_version')!r}, this fourrrr "
                             f"uses {GEOMETRY_VERSION}; recalibrate")
    payload = doc.get("payload")
    if not isinstance(payload, dict) or doc.get("sha256") != _digest(payload):
        raise ModelFileError(f"{path}: checksum mismatch, the file is corrupt or was edited")
    if kind is not None and doc.get("kind") != kind:
        raise ModelFileError(f"{path}: a {doc.get('kind')!r} model, not {kind!r}")
    return str(doc.get("kind")), payload


def metadata_fields(payload: dict, path: str | os.PathLike, kind: str, *names: str) -> tuple[Any, ...]:
    """The values of ``names`` in a model file's payload, in order; a missing one is a
    :class:`ModelFileError` naming the file, the kind and the field."""
    missing = [name for name in names if name not in payload]
    if missing:
        raise ModelFileError(f"{path}: {kind} metadata lacks {missing[0]!r}")
    return tuple(payload[name] for name in names)


def read_sidecar(path: str | os.PathLike, field: str, name: str, digest: str, what: str) -> tuple[Path, bytes]:
    """The file ``name`` (metadata field ``field``) beside the model file ``path``, read and checked
    against the SHA-256 ``digest`` recorded for it; ``what`` names it in the errors. Returns (its path, its bytes)."""
    path = Path(path)
    if Path(name).name != name:
        raise ModelFileError(f"{path}: {field} must be a file name beside the JSON, got {name!r}")
    side = path.parent / name
    try:
        data = side.read_bytes()
    except FileNotFoundError:
        raise ModelFileError(f"{path}: its {what} file {side} is missing") from None
    if hashlib.sha256(data).hexdigest() != digest:
        raise ModelFileError(f"{path}: {what} file {side} does not match the SHA-256 in the metadata "
                             f"(corrupt, or from another training run)")
    return side, data


class GeometricCompensator:
    """Inverse kinematics of a calibrated geometry."""

    kind = "geometric"

    def __init__(self, geometry: Geometry, mode: int = 1):
        self.geometry = geometry
        self.mode = mode

    def command(self, target_poses: npt.ArrayLike) -> npt.NDArray[np.float64]:
        return inverse(self.geometry, target_poses, mode=self.mode)

    def to_payload(self) -> dict:
        return {"geometry": self.geometry.to_dict(), "mode": self.mode}

    @classmethod
    def from_payload(cls, payload: dict) -> "GeometricCompensator":
        return cls(Geometry.from_dict(payload["geometry"]), mode=int(payload.get("mode", 1)))

    def save(self, path: str | os.PathLike) -> None:
        write_model_file(path, self.kind, self.to_payload())


def idw(points: npt.NDArray[np.float64], values: npt.NDArray[np.float64], queries: npt.NDArray[np.float64],
        power: float = IDW_POWER) -> npt.NDArray[np.float64]:
    """Inverse-distance weighting (Eq. 13): values at queries, exact at the points.

    points: (m, 3) [mm, mm, rad]; values: (m, k); queries: (n, 3). Returns (n, k). The
    distance counts phi at ``ORIENTATION_SCALE_MM`` per rad.
    """
    # Squared distances column by column: no (n, m, 3) temporary, ~3x faster for large n.
    d2 = np.subtract.outer(queries[:, 0], points[:, 0]) ** 2
    d2 += np.subtract.outer(queries[:, 1], points[:, 1]) ** 2
    d2 += (ORIENTATION_SCALE_MM * np.subtract.outer(queries[:, 2], points[:, 2])) ** 2
    exact = d2 < EXACT_DISTANCE_MM ** 2
    d2 = np.maximum(d2, EXACT_DISTANCE_MM ** 2)
    f = 1.0 / (d2 * np.sqrt(d2)) if power == 3.0 else d2 ** (-0.5 * power)  # p = 3 without a pow()
    f[exact] = 0.0
    out = (f @ values) / np.sum(f, axis=1, keepdims=True)
    hit = exact.any(axis=1)
    if hit.any():
        out[hit] = values[np.argmax(exact[hit], axis=1)]
    return out


class IDWCompensator:
    """Geometric compensation plus IDW of the residual errors at the measured poses.

    points: (m, 3) measured target poses [mm, mm, rad]; residuals: (m, 3) the pose errors
    left by the geometric model there [mm, mm, rad].
    """

    kind = "geometric+idw"

    def __init__(self, base: GeometricCompensator, points: npt.ArrayLike, residuals: npt.ArrayLike,
                 power: float = IDW_POWER, iterations: int = PREDISTORT_ITERATIONS):
        self.base = base
        self.points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        self.residuals = np.asarray(residuals, dtype=np.float64).reshape(-1, 3)
        if self.points.shape != self.residuals.shape or self.points.shape[0] == 0:
            raise ValueError(f"points {self.points.shape} and residuals {self.residuals.shape} must be equal (m, 3)")
        self.power = float(power)
        self.iterations = int(iterations)

    @property
    def geometry(self) -> Geometry:
        return self.base.geometry

    def predict_error(self, poses: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Residual error the geometric model leaves at poses (n, 3) -> (n, 3) [mm, mm, rad]."""
        p, _ = as_batch(poses, 3, "poses")
        return idw(self.points, self.residuals, p, self.power)

    def command(self, target_poses: npt.ArrayLike) -> npt.NDArray[np.float64]:
        t, single = as_batch(target_poses, 3, "target_poses")
        x = predistort(t, self.predict_error, self.iterations)
        out = self.base.command(x)
        return out[0] if single else out

    def to_payload(self) -> dict:
        return {"base": self.base.to_payload(), "points": self.points.tolist(), "residuals": self.residuals.tolist(),
                "power": self.power, "iterations": self.iterations}

    @classmethod
    def from_payload(cls, payload: dict) -> "IDWCompensator":
        return cls(GeometricCompensator.from_payload(payload["base"]), payload["points"], payload["residuals"],
                   payload["power"], payload["iterations"])

    def save(self, path: str | os.PathLike) -> None:
        write_model_file(path, self.kind, self.to_payload())


def predistort(targets: npt.NDArray[np.float64], error: Callable[[npt.NDArray[np.float64]], npt.NDArray[np.float64]],
               iterations: int) -> npt.NDArray[np.float64]:
    """Fixed point of ``x = target - error(x)``: the pose to ask the model for, shape (n, 3)."""
    x = targets.copy()
    for _ in range(iterations):
        x = targets - error(x)
    return x


def _lazy(module: str, function: str = "from_payload") -> Callable[[dict, Path], Any]:
    """A loader that imports its module (and so torch / SB3) only when such a file is loaded."""

    def load_it(payload: dict, path: Path) -> Any:
        import importlib

        return getattr(importlib.import_module(module), function)(payload, path)

    return load_it


#: Loaders by kind: ``loader(payload, path_of_the_json_file)``.
LOADERS: dict[str, Callable[[dict, Path], Any]] = {
    GeometricCompensator.kind: lambda payload, path: GeometricCompensator.from_payload(payload),
    IDWCompensator.kind: lambda payload, path: IDWCompensator.from_payload(payload),
    "residual-mlp": _lazy("fourrrr.learned"),
    "rl-policy": _lazy("fourrrr.rl"),
}


def load(path: str | os.PathLike) -> Compensator:
    """Load any saved compensator; refuses corrupt, unknown or mismatched files."""
    kind, payload = read_model_file(path)
    try:
        loader = LOADERS[kind]
    except KeyError:
        raise ModelFileError(f"{path}: unknown compensator kind {kind!r}; known: {', '.join(LOADERS)}") from None
    try:
        return loader(payload, Path(path))
    except ModelFileError:
        raise
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(f"{path}: {kind} payload is invalid ({exc})") from None
