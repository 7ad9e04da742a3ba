"""Reading a model file as a compensator (:func:`load_compensator`): its kind from :data:`KINDS`, the
robot and instrument it records, and the checks that they are the ones asked for.

A model file records the robot it was calibrated for (its description's text and SHA-256) and the
instrument whose frame its targets are in; a file whose record does not parse, does not hash to its
recorded SHA-256, or is not its geometry's robot is refused with one line naming the file.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from fourrrr.compensation.base import Compensator, robot_record
from fourrrr.compensation.framed import as_recorded, parse_instrument_record
from fourrrr.compensation.model_files import read_model_envelope
from fourrrr.compensation.registry import KINDS
from fourrrr.errors import InputError, ModelFileError
from fourrrr.io.model_file import RobotRecord
from fourrrr.io.shipped import model_or_shipped
from fourrrr.measure.instrument import Instrument, expect_instrument
from fourrrr.model.description import DEFAULT_ROBOT, RobotDescription, expect_robot, parse_robot_toml
from fourrrr.model.geometry import GEOMETRY_VERSION, Geometry

__all__ = ["GEOMETRY_VERSIONS", "load_compensator", "recorded_robot", "robot_of_payload"]

# --- the robot a model file records -------------------------------------------------------------

#: The geometry versions a model file may carry: the one written first, then the paper-only version 1.
GEOMETRY_VERSIONS = (GEOMETRY_VERSION, 1)
_SHA_SHOWN = 16  # hex digits of a robot's SHA-256 an error message shows


def _describe(robot: RobotDescription) -> str:
    return f"{robot.name!r} (sha256 {robot.sha256[:_SHA_SHOWN]})"


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def _parse_record(record: RobotRecord | None, path: Path) -> RobotDescription:
    """The robot of a file's record (None, a format-2 file: the paper's robot), parsed and checked."""
    if record is None:
        return DEFAULT_ROBOT
    try:
        robot = parse_robot_toml(record.text, "recorded robot")
    except InputError as exc:
        raise ModelFileError(
            f"{path}: the robot the model records is not a valid robot file ({_one_line(exc)})"
        ) from None
    if robot.sha256 != record.sha256:
        raise ModelFileError(
            f"{path}: the recorded robot's text is robot {_describe(robot)}, not the recorded "
            f"sha256 {record.sha256[:_SHA_SHOWN]}; the file was edited"
        )
    return robot


def recorded_robot(path: str | os.PathLike) -> RobotDescription:
    """The robot a model file was calibrated for (the paper's robot for a format-2 file)."""
    path = model_or_shipped(path)
    return _parse_record(read_model_envelope(path).robot, Path(path))


def _payload_geometry(payload: dict) -> dict | None:
    for holder in (payload, payload.get("base")):
        if isinstance(holder, dict) and isinstance(holder.get("geometry"), dict):
            return holder["geometry"]
    return None


def robot_of_payload(kind: str, payload: dict, path: Path) -> RobotRecord:
    """The robot of a payload written without ``robot=``: its geometry's (``geometry`` or
    ``base.geometry``), or, for a model built on another (``base_file``), the base file's."""
    geometry = _payload_geometry(payload)
    try:
        if geometry is not None:
            return robot_record(Geometry.from_dict(geometry).robot)
        base = payload.get("base_file")
        if isinstance(base, str) and base:
            cand = path.parent / base
            return robot_record(recorded_robot(cand if cand.is_file() else path.parent / Path(base).name))
    except (InputError, KeyError, TypeError, ValueError) as exc:
        if isinstance(exc, ModelFileError):
            raise
        raise ModelFileError(f"{path}: cannot tell the robot of this {kind} model ({_one_line(exc)})") from None
    raise ModelFileError(f"{path}: cannot tell the robot of this {kind} model: no geometry or base_file; pass robot=")


def _model_geometry(comp: Any) -> Geometry | None:
    """The geometry a compensator commands with (its own, or its base compensator's)."""
    for holder in (comp, getattr(comp, "base", None)):
        geometry = getattr(holder, "geometry", None)
        if isinstance(geometry, Geometry):
            return geometry
    return None


def load_compensator(
    path: str | os.PathLike, robot: RobotDescription | None = None, instrument: Instrument | None = None
) -> Compensator:
    """Load any saved compensator; refuses corrupt, unknown or mismatched files. A repository default
    ``models/<name>`` that is not there (a wheel installed elsewhere) is the shipped model of that name.

    robot: the robot it is to command (None: whichever robot the file records). A model calibrated for another robot is refused with one line, as is a file whose recorded
    robot does not parse, does not hash to its recorded SHA-256 or is not its geometry's robot.
    instrument: the instrument whose frame the targets are in (None: the one the file records); a
    model calibrated with another is refused. A model calibrated with an instrument other than the
    paper's tracker comes back as a :class:`~fourrrr.compensation.framed.FramedCompensator`."""
    path = model_or_shipped(path)
    found = read_model_envelope(path)
    model_robot = _parse_record(found.robot, Path(path))
    try:
        comp = KINDS[found.kind].load(found.payload, Path(path))
    except ModelFileError:
        raise
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(f"{path}: {found.kind} payload is invalid ({exc})") from None
    geometry = _model_geometry(comp)
    if geometry is not None and geometry.robot != model_robot:
        raise ModelFileError(
            f"{path}: the file records robot {_describe(model_robot)} but its geometry is of robot "
            f"{_describe(geometry.robot)}"
        )
    if robot is not None:
        wanted = expect_robot(robot, f"load_compensator {path}")
        if wanted != model_robot:
            raise ModelFileError(
                f"{path}: model was calibrated for robot {_describe(model_robot)}, not {_describe(wanted)}"
            )
    model_instrument, _ = parse_instrument_record(found.instrument, path)
    if instrument is not None:
        wanted_i = expect_instrument(instrument, f"load_compensator {path}")
        if wanted_i != model_instrument:
            raise ModelFileError(
                f"{path}: model was calibrated with instrument {model_instrument.name!r} (sha256 "
                f"{model_instrument.sha256[:_SHA_SHOWN]}), not {wanted_i.name!r} (sha256 {wanted_i.sha256[:_SHA_SHOWN]})"
            )
    return as_recorded(comp, found.instrument, path)
