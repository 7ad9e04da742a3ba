"""The model-file envelope (SPEC §8): a JSON document (format, versions, kind, the robot it was
calibrated for, payload) with a SHA-256 over all of it, and content-addressed sidecar files beside
it (weights, policies).

Format 3 records the robot description (SPEC §11) the model was calibrated for: its SHA-256 and
its robot-file text (:class:`RobotRecord`). Format 2 files (before robot files existed) carry no
robot and are read as the paper's robot. The io layer keeps the record as plain strings; the
compensation layer parses it and compares robots.

A corrupt, edited, malformed or mismatched file is refused with one line. The hash is unkeyed: it
detects corruption, not tampering; safety against a crafted file comes from loading nothing
executable (no pickle) and accepting no value outside the schema.

This module knows no compensator and keeps no table of them: its callers pass the kinds they know
and the geometry versions they read (:func:`read_envelope`, :func:`write_envelope`).
``fourrrr.compensation.model_files`` is that caller: it validates each payload against its kind's
JSON Schema before any field is used.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import re
from collections.abc import Collection
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fourrrr.errors import InputError, ModelFileError
from fourrrr.io.files import atomic_write_bytes, read_input_bytes
from fourrrr.io.shipped import model_or_shipped

FILE_FORMAT = "fourrrr-compensator"
#: 2: the checksum covers the whole envelope (kind and versions too); 3: and the robot it was calibrated
#: for; 4: and the instrument it was calibrated with (SPEC §12), with its registration.
FILE_FORMAT_VERSION = 4
#: Format versions read: 2 (no robot recorded: the paper's robot), 3 (no instrument recorded: the
#: paper's tracker in the base frame) and this one.
READ_FORMAT_VERSIONS = (2, 3, FILE_FORMAT_VERSION)
#: Largest recorded robot-file text [characters] (a robot file is at most 1 MiB; today's are < 2 kB).
MAX_ROBOT_TEXT = 1 << 20


@dataclass(frozen=True)
class RobotRecord:
    """The robot a model was calibrated for, as a model file records it: the description's
    SHA-256 (64 hex digits, of its numbers) and its robot-file TOML text (SPEC §11)."""

    sha256: str
    text: str

    def to_dict(self) -> dict[str, str]:
        return {"sha256": self.sha256, "toml": self.text}


@dataclass(frozen=True)
class InstrumentRecord:
    """The instrument a model was calibrated with, as a model file records it: the instrument's
    SHA-256 (of its numbers), its instrument-file TOML text (SPEC §12) and its registration (frame,
    mounts; None for an instrument read in the base frame at its nominal points)."""

    sha256: str
    text: str
    registration: dict | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"sha256": self.sha256, "toml": self.text, "registration": self.registration}


@dataclass(frozen=True)
class ModelFile:
    """A model file, read and verified: its kind, its payload (schema-checked), the robot it records
    (None for a format-2 file: the paper's robot) and its format version."""

    kind: str
    payload: dict
    robot: RobotRecord | None
    format_version: int
    instrument: InstrumentRecord | None = None


#: Largest model JSON read [bytes]: a compensator's metadata is kilobytes (an IDW model of 10^5
#: poses ~20 MB); anything larger is not one, and reading it whole would only cost memory.
MAX_MODEL_FILE_BYTES = 64 * 2**20
#: Largest weights / policy file beside a model JSON [bytes] (today's are < 0.3 MB).
MAX_SIDECAR_BYTES = 256 * 2**20
#: The fields of an envelope by format version (the checksum is over all of them).
_ENVELOPE_FIELDS: dict[int, tuple[str, ...]] = {
    2: ("format", "format_version", "geometry_version", "kind", "payload"),
    3: ("format", "format_version", "geometry_version", "kind", "robot", "payload"),
    4: ("format", "format_version", "geometry_version", "kind", "robot", "instrument", "payload"),
}


def _canonical(obj: Any) -> bytes:
    return json.dumps(obj, sort_keys=True, allow_nan=False, separators=(",", ":")).encode()


def _digest(doc: dict, version: int = FILE_FORMAT_VERSION) -> str:
    """SHA-256 of every field of the envelope of format ``version`` but the checksum itself: the
    kind, the versions and the robot are covered, not only the payload."""
    return hashlib.sha256(_canonical({k: doc.get(k) for k in _ENVELOPE_FIELDS[version]})).hexdigest()


def sidecar_name(path: str | os.PathLike, data: bytes, suffix: str) -> str:
    """Content-addressed name of a file beside the model JSON ``path``: ``<stem>-<sha256[:16]><suffix>``.
    A new model's weights never overwrite the old model's, so the JSON's ``os.replace`` switches
    from one whole model to the other."""
    return f"{Path(path).stem}-{hashlib.sha256(data).hexdigest()[:16]}{suffix}"


def write_envelope(
    path: str | os.PathLike,
    kind: str,
    payload: dict,
    sidecars: dict[str, tuple[str, bytes]] | None = None,
    *,
    robot: RobotRecord,
    geometry_version: int,
    instrument: InstrumentRecord,
) -> Path:
    """Save a compensator: ``sidecars`` (``{field: (suffix, bytes)}``, e.g. ``{"weights_file": (".pt", b)}``)
    first, each under its content-addressed :func:`sidecar_name` (``payload[field]`` its name,
    ``payload[<field minus _file>_sha256]`` its SHA-256), then the JSON envelope (format, versions,
    kind, robot, instrument, payload, checksum of all of them), each atomically. ``robot``: the robot
    the model was calibrated for; ``instrument``: the instrument it was calibrated with; ``geometry_version``: the version of its geometry parameters. The envelope
    knows no kinds: ``fourrrr.compensation.write_model_file`` checks the kind and finds the robot.
    Sidecars of the model the JSON replaced that the new one does not use are removed last: at every
    moment the file at ``path`` is a whole model, the old one or the new one. Returns the JSON's path."""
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
    doc = {
        "format": FILE_FORMAT,
        "format_version": FILE_FORMAT_VERSION,
        "geometry_version": geometry_version,
        "kind": kind,
        "robot": robot.to_dict(),
        "instrument": instrument.to_dict(),
        "payload": payload,
    }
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
    try:  # bounded, regular files only (read_input_bytes' refusals are ValueErrors)
        doc = json.loads(read_input_bytes(path, "model file", MAX_MODEL_FILE_BYTES)) if path.is_file() else None
    except (OSError, ValueError, RecursionError):
        return set()
    payload = doc.get("payload") if isinstance(doc, dict) else None
    if not isinstance(payload, dict):
        return set()
    pattern = re.compile(re.escape(path.stem) + r"-[0-9a-f]{16}\.[A-Za-z0-9]+")
    return {v for k, v in payload.items() if k.endswith("_file") and isinstance(v, str) and pattern.fullmatch(v)}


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


_ROBOT_RECORD_SCHEMA: dict = {
    "type": "object",
    "required": ["sha256", "toml"],
    "additionalProperties": False,
    "properties": {
        "sha256": {"type": "string", "pattern": "^[0-9a-f]{64}$"},
        "toml": {"type": "string", "minLength": 1, "maxLength": MAX_ROBOT_TEXT},
    },
}


_INSTRUMENT_RECORD_SCHEMA: dict = {
    "type": "object",
    "required": ["sha256", "toml", "registration"],
    "additionalProperties": False,
    "properties": {
        "sha256": {"type": "string", "pattern": "^[0-9a-f]{64}$"},
        "toml": {"type": "string", "minLength": 1, "maxLength": MAX_ROBOT_TEXT},
        "registration": {"type": ["object", "null"]},  # its own schema: the compensation layer's
    },
}


def read_envelope(
    path: str | os.PathLike,
    *,
    known_kinds: Collection[str],
    geometry_versions: Collection[int],
    kind: str | None = None,
) -> ModelFile:
    """Read and verify a model file's envelope (format, versions, fields, checksum, recorded robot):
    its kind must be one of ``known_kinds`` (and ``kind``, when given), its geometry version one of
    ``geometry_versions``. The payload is returned as read: checking it against its kind's schema is
    the caller's (``fourrrr.compensation.read_model_envelope``), which knows the kinds."""
    path = Path(path)
    data = read_input_bytes(path, "model file", MAX_MODEL_FILE_BYTES, error=ModelFileError)
    doc = parse_json(data, path, "fourrrr model file")
    if not isinstance(doc, dict) or doc.get("format") != FILE_FORMAT:
        raise ModelFileError(
            f"{path}: not a fourrrr compensator file (format field is {doc.get('format')!r})"
            if isinstance(doc, dict)
            else f"{path}: not a fourrrr compensator file"
        )
    version = doc.get("format_version")
    if isinstance(version, bool) or version not in READ_FORMAT_VERSIONS:
        raise ModelFileError(
            f"{path}: file format version {version!r}, this fourrrr reads "
            f"{' and '.join(map(str, READ_FORMAT_VERSIONS))} (format 1 files, whose checksum did not cover "
            f"the kind, are no longer trusted); calibrate or train again"
        )
    found_geometry = doc.get("geometry_version")
    if isinstance(found_geometry, bool) or found_geometry not in geometry_versions:
        raise ModelFileError(
            f"{path}: made for geometry version {found_geometry!r}, this fourrrr "
            f"reads {' and '.join(map(str, sorted(geometry_versions)))}; recalibrate"
        )
    fields = _ENVELOPE_FIELDS[version]
    extra = sorted(set(doc) - set(fields) - {"sha256"})
    if extra:
        raise ModelFileError(f"{path}: unexpected field {extra[0]!r} in the model file")
    if doc.get("sha256") != _digest(doc, version):
        raise ModelFileError(f"{path}: checksum mismatch, the file is corrupt or was edited")
    robot = None
    if "robot" in fields:
        if "robot" not in doc:
            raise ModelFileError(f"{path}: a format {version} model file must record its robot (field 'robot')")
        validate(doc.get("robot"), _ROBOT_RECORD_SCHEMA, path, "recorded robot")
        robot = RobotRecord(doc["robot"]["sha256"], doc["robot"]["toml"])
    instrument = None
    if "instrument" in fields:
        if "instrument" not in doc:
            raise ModelFileError(
                f"{path}: a format {version} model file must record its instrument (field 'instrument')"
            )
        validate(doc.get("instrument"), _INSTRUMENT_RECORD_SCHEMA, path, "recorded instrument")
        rec = doc["instrument"]
        instrument = InstrumentRecord(rec["sha256"], rec["toml"], rec["registration"])
    found = doc["kind"]
    if found not in known_kinds:
        raise ModelFileError(f"{path}: unknown compensator kind {found!r}; known: {', '.join(known_kinds)}")
    if kind is not None and found != kind:
        raise ModelFileError(f"{path}: a {found!r} model, not {kind!r}")
    return ModelFile(found, doc["payload"], robot, version, instrument)


def validate(instance: Any, schema: dict, path: str | os.PathLike, what: str) -> None:
    """Check ``instance`` against a JSON Schema; the first violation is a :class:`ModelFileError`
    naming the file and the field path (``payload.base.points[3]``)."""
    import jsonschema

    error = jsonschema.exceptions.best_match(jsonschema.Draft202012Validator(schema).iter_errors(instance))
    if error is not None:
        error = _closest_branch(error)
        where = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in error.absolute_path)
        raise ModelFileError(f"{path}: {what}: field {where.lstrip('.') or '(top level)'}: {_short(error.message)}")


def _closest_branch(error: Any) -> Any:
    """For a value that fits none of a ``oneOf``/``anyOf`` (e.g. a geometry of version 2 or 1), the
    error of the branch it came closest to (the fewest errors, when one branch has fewest), so that
    the message names the field that is wrong rather than the whole value."""
    import jsonschema

    while error.context:
        branches: dict[Any, list] = {}
        for e in error.context:
            branches.setdefault(e.relative_schema_path[0] if e.relative_schema_path else None, []).append(e)
        sizes = sorted(len(b) for b in branches.values())
        if len(sizes) > 1 and sizes[0] == sizes[1]:
            break  # no branch is closer than another
        error = jsonschema.exceptions.best_match(min(branches.values(), key=len))
    return error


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
        raise ModelFileError(
            f"{path}: {what} file {side} does not match the SHA-256 in the metadata "
            f"(corrupt, or from another training run)"
        )
    return side, data


def model_files(path: str | os.PathLike) -> list[Path]:
    """Every file a model reads: the JSON, its sidecars and, for a model built on another, that
    model's files (``base_file``). Best effort on a bad file (what it names so far), so that an
    output can be checked against them before the model is loaded and refused."""
    path = model_or_shipped(path)
    out: list[Path] = []
    todo = [path]
    while todo and len(out) < 16:  # a base chain longer than this is a crafted loop
        p = todo.pop()
        out.append(p)
        try:
            small = p.is_file() and p.stat().st_size <= MAX_MODEL_FILE_BYTES
            payload = (
                json.loads(read_input_bytes(p, "model file", MAX_MODEL_FILE_BYTES)).get("payload", {}) if small else {}
            )
        except (OSError, ValueError, RecursionError, AttributeError):
            continue
        if not isinstance(payload, dict):
            continue
        for field, name in payload.items():
            if field.endswith("_file") and isinstance(name, str) and name:
                (todo if field == "base_file" else out).append(p.parent / name)
    return out
