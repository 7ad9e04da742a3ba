"""Model files as the compensation layer reads and writes them: the io layer's envelope
(:mod:`fourrrr.io.model_file`) with this layer's knowledge of the kinds added. A payload is checked
against its kind's JSON Schema (:data:`~fourrrr.compensation.registry.KINDS`) before anyone uses it,
so a loader sees only well-formed values; a file written without ``robot=`` records the robot the
registry finds for its payload."""

from __future__ import annotations

import os
from pathlib import Path

from fourrrr.io.model_file import InstrumentRecord, ModelFile, RobotRecord, read_envelope, validate, write_envelope


def read_model_envelope(path: str | os.PathLike, kind: str | None = None) -> ModelFile:
    """Read, verify and validate a compensator file: its kind, payload, the robot it records and its
    format version. With ``kind``, a file of another kind is refused."""
    from fourrrr.compensation.loading import GEOMETRY_VERSIONS
    from fourrrr.compensation.registry import KINDS  # the registry imports the kinds' modules

    found = read_envelope(path, known_kinds=tuple(KINDS), geometry_versions=GEOMETRY_VERSIONS, kind=kind)
    validate(found.payload, KINDS[found.kind].schema(), path, f"{found.kind} model")
    return found


def read_model_file(path: str | os.PathLike, kind: str | None = None) -> tuple[str, dict]:
    """:func:`read_model_envelope`'s (kind, payload)."""
    found = read_model_envelope(path, kind)
    return found.kind, found.payload


def write_model_file(
    path: str | os.PathLike,
    kind: str,
    payload: dict,
    sidecars: dict[str, tuple[str, bytes]] | None = None,
    *,
    robot: RobotRecord | None = None,
    instrument: InstrumentRecord | None = None,
) -> Path:
    """Save a compensator of a registered ``kind`` (:func:`fourrrr.io.model_file.write_envelope`:
    sidecars first, then the envelope, each atomically). ``robot``: the robot the model was calibrated
    for (default: the one the registry finds for the payload, e.g. its geometry's); ``instrument``: the
    instrument it was calibrated with (default: the paper's tracker in the base frame)."""
    from fourrrr.compensation.loading import GEOMETRY_VERSIONS, robot_of_payload
    from fourrrr.compensation.registry import KINDS
    from fourrrr.errors import ModelFileError

    if kind not in KINDS:
        raise ModelFileError(f"{path}: unknown compensator kind {kind!r}; known: {', '.join(KINDS)}")
    if robot is None:
        robot = robot_of_payload(kind, payload, Path(path))
    if instrument is None:
        from fourrrr.compensation.framed import instrument_record

        instrument = instrument_record()
    return write_envelope(
        path, kind, payload, sidecars, robot=robot, geometry_version=GEOMETRY_VERSIONS[0], instrument=instrument
    )
