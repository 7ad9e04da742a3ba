"""Compensators: target poses in, joint commands out (SPEC §8).

Every compensator has ``command(target_poses) -> alpha_cmd`` and saves to / loads from one
file. Compensation acts in joint space: the inverse kinematics of the calibrated model,
for a target pre-distorted by the error still predicted there.

- :class:`GeometricCompensator`: inverse kinematics of a (calibrated) geometry;
- :class:`IDWCompensator`: the geometric one plus inverse-distance weighting (Eq. 13,
  ``f(d) = 1/d^p``, p = 3) of the residual errors measured at the calibration poses; exact
  at a measured pose. The target is pre-distorted to the fixed point ``x + e(x) = target``.

Files are a JSON envelope (format, versions, kind, payload) with a SHA-256 over all of it, and
the payload is validated against its kind's JSON Schema (:data:`KINDS`) before any field is
used; a corrupt, edited, malformed or mismatched file is refused with one line. The hash is
unkeyed: it detects corruption, not tampering; safety against a crafted file comes from loading
nothing executable (no pickle) and accepting no value outside the schema.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib
import json
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

from fourrrr.io.files import atomic_write_bytes, read_input_bytes
from fourrrr.model.geometry import GEOMETRY_SCHEMA, GEOMETRY_VERSION, Geometry
from fourrrr.model.kinematics import as_batch, inverse
from fourrrr.errors import InputError, ModelFileError

FILE_FORMAT = "fourrrr-compensator"
FILE_FORMAT_VERSION = 2  # 2: the checksum covers the whole envelope (kind and versions too)
IDW_POWER = 3.0  # Eq. 13: f(d) = 1/d^3
MAX_IDW_POWER = 16.0  # a larger power is nearest-neighbour in all but name, and overflows d^-p [-]
MAX_PREDISTORT_ITERATIONS = 50  # a file asking more is not ours (a crafted one could hang the caller) [-]
ORIENTATION_SCALE_MM = 112.0  # IDW distance: 1 rad of phi counts as L3 mm of travel [mm/rad]
EXACT_DISTANCE_MM = 1e-9  # closer than this a target *is* the measured pose [mm]
PREDISTORT_ITERATIONS = 3  # fixed-point passes of x = target - e(x)



@runtime_checkable
class Compensator(Protocol):
    """Targets in, encoder commands out."""

    kind: str

    def command(self, target_poses: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Commands for targets (3,) or (n, 3) [mm, mm, rad] -> (4,) or (n, 4) [rad]."""
        ...

    def save(self, path: str | os.PathLike) -> None:
        ...


#: Largest model JSON read [bytes]: a compensator's metadata is kilobytes (an IDW model of 10^5
#: poses ~20 MB); anything larger is not one, and reading it whole would only cost memory.
MAX_MODEL_FILE_BYTES = 64 * 2**20
#: Largest weights / policy file beside a model JSON [bytes] (today's are < 0.3 MB).
MAX_SIDECAR_BYTES = 256 * 2**20
_ENVELOPE_FIELDS = ("format", "format_version", "geometry_version", "kind", "payload")


def _canonical(obj: Any) -> bytes:
    return json.dumps(obj, sort_keys=True, allow_nan=False, separators=(",", ":")).encode()


def _digest(doc: dict) -> str:
    """SHA-256 of every field of the envelope but the checksum itself: the kind and versions are
    covered, not only the payload."""
    return hashlib.sha256(_canonical({k: doc.get(k) for k in _ENVELOPE_FIELDS})).hexdigest()


def sidecar_name(path: str | os.PathLike, data: bytes, suffix: str) -> str:
    """Content-addressed name of a file beside the model JSON ``path``: ``<stem>-<sha256[:16]><suffix>``.
    A new model's weights never overwrite the old model's, so the JSON's ``os.replace`` switches
    from one whole model to the other."""
    return f"{Path(path).stem}-{hashlib.sha256(data).hexdigest()[:16]}{suffix}"


def write_model_file(path: str | os.PathLike, kind: str, payload: dict,
                     sidecars: dict[str, tuple[str, bytes]] | None = None) -> Path:
    """Save a compensator: ``sidecars`` (``{field: (suffix, bytes)}``, e.g. ``{"weights_file": (".pt", b)}``)
    first, each under its content-addressed :func:`sidecar_name` (``payload[field]`` its name,
    ``payload[<field minus _file>_sha256]`` its SHA-256), then the JSON envelope (format, versions,
    kind, payload, checksum of all of them), each atomically. Sidecars of the model the JSON replaced
    that the new one does not use are removed last: at every moment the file at ``path`` is a whole
    model, the old one or the new one. Returns the JSON's path."""
    path = Path(path)
    payload = dict(payload)
    new_sidecars: set[str] = set()
    for field, (suffix, data) in (sidecars or {}).items():
        name = sidecar_name(path, data, suffix)
        atomic_write_bytes(path.parent / name, data)
        payload[field] = name
        payload[f"{field.removesuffix('_file')}_sha256"] = hashlib.sha256(data).hexdigest()
        new_sidecars.add(name)
    old_sidecars = _own_sidecars(path)
    doc = {"format": FILE_FORMAT, "format_version": FILE_FORMAT_VERSION, "geometry_version": GEOMETRY_VERSION,
           "kind": kind, "payload": payload}
    doc["sha256"] = _digest(doc)
    atomic_write_bytes(path, json.dumps(doc, indent=1, allow_nan=False).encode())
    new_sidecars |= {v for k, v in payload.items() if k.endswith("_file") and isinstance(v, str)}  # kept ones too
    for name in old_sidecars - new_sidecars:
        with contextlib.suppress(OSError):  # a stale file left behind costs disk, not correctness
            (path.parent / name).unlink()
    return path


def _own_sidecars(path: Path) -> set[str]:
    """Names of the content-addressed sidecars the model JSON at ``path`` now refers to (empty when
    there is none, or it is not a readable model file of ours)."""
    try:
        doc = json.loads(path.read_bytes()) if path.is_file() else None
    except (OSError, ValueError, RecursionError):
        return set()
    payload = doc.get("payload") if isinstance(doc, dict) else None
    if not isinstance(payload, dict):
        return set()
    pattern = re.compile(re.escape(path.stem) + r"-[0-9a-f]{16}\.[A-Za-z0-9]+")
    return {v for k, v in payload.items()
            if k.endswith("_file") and isinstance(v, str) and pattern.fullmatch(v)}


def _refuse_constant(name: str) -> float:
    raise InputError(f"{name} is not a number JSON allows")


def _finite_float(text: str) -> float:
    v = float(text)
    if not math.isfinite(v):
        raise InputError(f"{text} overflows a float")
    return v


def parse_json(data: bytes, path: str | os.PathLike, what: str) -> Any:
    """Strict JSON of a file we read: UTF-8, no NaN / Infinity, no number that overflows, nesting
    within Python's limits; anything else a :class:`ModelFileError` naming ``path``."""
    try:
        return json.loads(data.decode("utf-8"), parse_constant=_refuse_constant, parse_float=_finite_float)
    except UnicodeDecodeError as exc:
        raise ModelFileError(f"{path}: not a {what} (not UTF-8 text: {exc.reason} at byte {exc.start})") from None
    except RecursionError:
        raise ModelFileError(f"{path}: not a {what} (JSON nested too deeply)") from None
    except ValueError as exc:  # json.JSONDecodeError is one
        raise ModelFileError(f"{path}: not a {what} (corrupt or not JSON: {exc})") from None


def read_model_file(path: str | os.PathLike, kind: str | None = None) -> tuple[str, dict]:
    """Read, verify and validate a compensator file; returns (kind, payload). With ``kind``, a file of
    another kind is refused. The payload is checked against its kind's schema (:data:`KINDS`) before
    anyone uses it, so a loader sees only well-formed values."""
    path = Path(path)
    data = read_input_bytes(path, "model file", MAX_MODEL_FILE_BYTES, error=ModelFileError)
    doc = parse_json(data, path, "fourrrr model file")
    if not isinstance(doc, dict) or doc.get("format") != FILE_FORMAT:
        raise ModelFileError(f"{path}: not a fourrrr compensator file (format field is {doc.get('format')!r})"
                             if isinstance(doc, dict) else f"{path}: not a fourrrr compensator file")
    if doc.get("format_version") != FILE_FORMAT_VERSION:
        raise ModelFileError(f"{path}: file format version {doc.get('format_version')!r}, this fourrrr reads "
                             f"{FILE_FORMAT_VERSION} (format 1 files, whose checksum did not cover the kind, are no longer "
                             f"trusted); calibrate or train again")
    if doc.get("geometry_version") != GEOMETRY_VERSION:
        raise ModelFileError(f"{path}: made for geometry version {doc.get('geometry_version')!r}, this fourrrr "
                             f"uses {GEOMETRY_VERSION}; recalibrate")
    extra = sorted(set(doc) - set(_ENVELOPE_FIELDS) - {"sha256"})
    if extra:
        raise ModelFileError(f"{path}: unexpected field {extra[0]!r} in the model file")
    if doc.get("sha256") != _digest(doc):
        raise ModelFileError(f"{path}: checksum mismatch, the file is corrupt or was edited")
    found = doc["kind"]
    if found not in KINDS:
        raise ModelFileError(f"{path}: unknown compensator kind {found!r}; known: {', '.join(KINDS)}")
    if kind is not None and found != kind:
        raise ModelFileError(f"{path}: a {found!r} model, not {kind!r}")
    validate(doc["payload"], KINDS[found].schema(), path, f"{found} model")
    return found, doc["payload"]


def validate(instance: Any, schema: dict, path: str | os.PathLike, what: str) -> None:
    """Check ``instance`` against a JSON Schema; the first violation is a :class:`ModelFileError`
    naming the file and the field path (``payload.base.points[3]``)."""
    import jsonschema

    error = jsonschema.exceptions.best_match(jsonschema.Draft202012Validator(schema).iter_errors(instance))
    if error is not None:
        where = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in error.absolute_path)
        raise ModelFileError(f"{path}: {what}: field {where.lstrip('.') or '(top level)'}: {_short(error.message)}")


def _short(message: str, limit: int = 160) -> str:
    return message if len(message) <= limit else message[:limit] + " …"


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
    if not isinstance(name, str) or Path(name).name != name or name in ("", ".", ".."):
        raise ModelFileError(f"{path}: {field} must be a file name beside the JSON, got {name!r}")
    side = path.parent / name
    data = read_input_bytes(side, f"{what} file of {path}", MAX_SIDECAR_BYTES, error=ModelFileError)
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
            raise InputError(f"points {self.points.shape} and residuals {self.residuals.shape} must be equal (m, 3)")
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


def _pose_rows(max_rows: int = 10**6) -> dict:
    """JSON Schema of a list of (x_mm, y_mm, phi_rad) rows."""
    return {"type": "array", "minItems": 1, "maxItems": max_rows,
            "items": {"type": "array", "minItems": 3, "maxItems": 3, "items": {"type": "number"}}}


#: Payload schemas of the two model-based kinds (the learned kinds keep theirs beside their code).
GEOMETRIC_SCHEMA: dict = {
    "type": "object", "required": ["geometry", "mode"], "additionalProperties": False,
    "properties": {"geometry": GEOMETRY_SCHEMA, "mode": {"enum": [1, -1]}},
}
IDW_SCHEMA: dict = {
    "type": "object", "required": ["base", "points", "residuals", "power", "iterations"],
    "additionalProperties": False,
    "properties": {"base": GEOMETRIC_SCHEMA, "points": _pose_rows(), "residuals": _pose_rows(),
                   "power": {"type": "number", "exclusiveMinimum": 0, "maximum": MAX_IDW_POWER},
                   "iterations": {"type": "integer", "minimum": 0, "maximum": MAX_PREDISTORT_ITERATIONS}},
}


def _lazy(module: str, attribute: str) -> Callable[..., Any]:
    """``module.attribute``, imported only when used (the learned kinds import torch / SB3)."""

    def get(*args: Any) -> Any:
        value = getattr(importlib.import_module(module), attribute)
        return value(*args) if args else value

    return get


@dataclass(frozen=True)
class Kind:
    """A compensator kind of the model file: ``load(payload, json_path)`` builds it from a payload
    that ``schema()`` (a JSON Schema) has already accepted."""

    load: Callable[[dict, Path], Any]
    schema: Callable[[], dict]


#: Every kind a model file can have.
KINDS: dict[str, Kind] = {
    GeometricCompensator.kind: Kind(lambda payload, path: GeometricCompensator.from_payload(payload),
                                    lambda: GEOMETRIC_SCHEMA),
    IDWCompensator.kind: Kind(lambda payload, path: IDWCompensator.from_payload(payload), lambda: IDW_SCHEMA),
    "residual-mlp": Kind(_lazy("fourrrr.compensation.residual_mlp", "from_payload"), _lazy("fourrrr.compensation.residual_mlp", "PAYLOAD_SCHEMA")),
    "rl-policy": Kind(_lazy("fourrrr.rl", "from_payload"), _lazy("fourrrr.rl", "PAYLOAD_SCHEMA")),
}


def model_files(path: str | os.PathLike) -> list[Path]:
    """Every file a model reads: the JSON, its sidecars and, for a model built on another, that
    model's files (``base_file``). Best effort on a bad file (what it names so far), so that an
    output can be checked against them before the model is loaded and refused."""
    path = Path(path)
    out, todo = [], [path]
    while todo and len(out) < 16:  # a base chain longer than this is a crafted loop
        p = todo.pop()
        out.append(p)
        try:
            small = p.is_file() and p.stat().st_size <= MAX_MODEL_FILE_BYTES
            payload = json.loads(p.read_bytes()).get("payload", {}) if small else {}
        except (OSError, ValueError, RecursionError, AttributeError):
            continue
        if not isinstance(payload, dict):
            continue
        for field, name in payload.items():
            if field.endswith("_file") and isinstance(name, str) and name:
                (todo if field == "base_file" else out).append(p.parent / name)
    return out


def load(path: str | os.PathLike) -> Compensator:
    """Load any saved compensator; refuses corrupt, unknown or mismatched files."""
    kind, payload = read_model_file(path)
    try:
        return KINDS[kind].load(payload, Path(path))
    except ModelFileError:
        raise
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(f"{path}: {kind} payload is invalid ({exc})") from None
