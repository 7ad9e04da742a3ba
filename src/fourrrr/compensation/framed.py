"""A compensator calibrated with an instrument (SPEC §12): targets in the instrument's frame.

A model calibrated from an instrument's readings commands targets given in that instrument's frame
(a workpiece the same instrument measured): x, y the tool point (the instrument's point 1), phi the
platform's orientation there. :class:`FramedCompensator` maps such targets through the model's
registration (:class:`~fourrrr.calibration.registration.Registration`) to the base-frame platform
poses its inner compensator commands; ``frame="base"`` takes base-frame targets as they are. Its
model file records the instrument (hash and text) and the registration beside the robot.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import numpy.typing as npt

from fourrrr.calibration.registration import Registration
from fourrrr.errors import InputError, ModelFileError
from fourrrr.io.model_file import InstrumentRecord, validate
from fourrrr.measure.instrument import DEFAULT_INSTRUMENT, Instrument, instrument_text, parse_instrument_toml
from fourrrr.model.description import RobotDescription

TARGET_FRAMES = ("instrument", "base")

_PAIR = {"type": "array", "minItems": 2, "maxItems": 2, "items": {"type": "number"}}
#: JSON Schema of a recorded registration (``Registration.to_dict``).
REGISTRATION_SCHEMA: dict = {
    "type": "object",
    "required": ["placement", "points_uv_mm", "std", "held", "rms_mm"],
    "additionalProperties": False,
    "properties": {
        "placement": {
            "type": "object",
            "required": ["theta_rad", "tx_mm", "ty_mm"],
            "additionalProperties": False,
            "properties": {k: {"type": "number"} for k in ("theta_rad", "tx_mm", "ty_mm")},
        },
        "points_uv_mm": {"type": "array", "minItems": 1, "maxItems": 16, "items": _PAIR},
        "std": {"type": "array", "maxItems": 35, "items": {"type": "number", "minimum": 0}},
        "held": {"type": "array", "maxItems": 32, "items": {"type": "boolean"}},
        "rms_mm": {"type": "number", "minimum": 0},
    },
}


def instrument_record(
    instrument: Instrument = DEFAULT_INSTRUMENT, registration: Registration | None = None
) -> InstrumentRecord:
    """What a model file records of the instrument it was calibrated with."""
    return InstrumentRecord(
        instrument.sha256, instrument_text(instrument), None if registration is None else registration.to_dict()
    )


def parse_instrument_record(
    record: InstrumentRecord | None, path: str | os.PathLike
) -> tuple[Instrument, Registration | None]:
    """The instrument and registration a model file records (None, a format 2 or 3 file: the paper's
    tracker, no registration), parsed and checked."""
    if record is None:
        return DEFAULT_INSTRUMENT, None
    try:
        instrument = parse_instrument_toml(record.text, "recorded instrument")
    except InputError as exc:
        raise ModelFileError(
            f"{path}: the instrument the model records is not a valid instrument file ({exc})"
        ) from None
    if instrument.sha256 != record.sha256:
        raise ModelFileError(
            f"{path}: the recorded instrument's text does not hash to its recorded sha256; the file was edited"
        )
    if record.registration is None:
        return instrument, None
    validate(record.registration, REGISTRATION_SCHEMA, path, "recorded registration")
    try:
        return instrument, Registration.from_dict(instrument, record.registration)
    except InputError as exc:
        raise ModelFileError(f"{path}: recorded registration: {exc}") from None


def unread_as_nan(sigma: npt.ArrayLike, instrument: Instrument) -> npt.NDArray[np.float64]:
    """A predictive σ (n, 3) [mm, mm, rad] of a model calibrated with ``instrument``: its φ column NaN
    when the instrument reads one point (no orientation), else as it is."""
    out = np.array(sigma, dtype=np.float64)
    if instrument.n_points < 2:
        out[..., 2] = np.nan
    return out


def as_recorded(comp: Any, record: InstrumentRecord | None, path: str | os.PathLike) -> Any:
    """``comp`` (loaded from the model file ``path``) framed as the file's instrument ``record`` says: a
    :class:`FramedCompensator` for a model calibrated with a lab's instrument, else ``comp`` itself."""
    instrument, registration = parse_instrument_record(record, path)
    if registration is not None or instrument != DEFAULT_INSTRUMENT:
        return FramedCompensator(comp, instrument, registration)
    return comp


class FramedCompensator:
    """``inner`` (any compensator of the base frame) commanding targets given in the frame of the
    instrument it was calibrated with. ``registration``: that instrument's identified frame and
    mounts (None: an instrument read in the base frame at its nominal points). Every other attribute
    (``identification``, ``predict_sigma``, ``domain`` ...) is the inner compensator's."""

    def __init__(self, inner: Any, instrument: Instrument, registration: Registration | None):
        self.inner = inner
        self.instrument = instrument
        self.registration = registration
        self.kind: str = str(inner.kind)

    @property
    def robot(self) -> RobotDescription:
        return self.inner.robot

    def __getattr__(self, name: str) -> Any:
        if name == "inner":  # not yet set (copy, unpickling): no recursion
            raise AttributeError(name)
        if name == "command_from":  # an order-dependent inner (an RL policy): both arguments in the targets' frame
            inner_from = self.inner.command_from  # AttributeError where the inner has none
            return lambda target_poses, previous_poses, frame="instrument": inner_from(
                self.to_base(target_poses, frame), self.to_base(previous_poses, frame)
            )
        return getattr(self.inner, name)

    def frame_line(self, frame: str = "instrument") -> str:
        """One line: the frame the targets are read in."""
        if frame == "base" or self.registration is None:
            return "targets in the robot's base frame"
        return f"targets in the frame of instrument {self.instrument.name!r} (x, y: its point 1; phi: the platform's orientation there)"

    def to_base(self, target_poses: npt.ArrayLike, frame: str = "instrument") -> npt.NDArray[np.float64]:
        """Targets (3,) or (m, 3) [mm, mm, rad] in ``frame`` -> the base-frame platform poses to command."""
        if frame not in TARGET_FRAMES:
            raise InputError(f"frame must be one of {', '.join(TARGET_FRAMES)}, got {frame!r}")
        t = np.asarray(target_poses, dtype=np.float64)
        if frame == "base" or self.registration is None:
            return t
        return self.registration.targets_to_base(t)

    def command(
        self, target_poses: npt.ArrayLike, frame: str = "instrument", approach: Any = "home"
    ) -> npt.NDArray[np.float64]:
        """Commands (n,) or (m, n) [rad] for targets (3,) or (m, 3) [mm, mm, rad] in ``frame``; ``approach``
        (a direction-dependent inner model's, ``LearnedCompensator.command``) is joint-space, passed on."""
        base = self.to_base(target_poses, frame)
        if getattr(self.inner, "direction_dependent", False):
            return self.inner.command(base, approach=approach)
        return self.inner.command(base)

    def predict_sigma(
        self, target_poses: npt.ArrayLike, frame: str = "instrument", approach: Any = "home"
    ) -> npt.NDArray[np.float64]:
        """The inner model's predictive σ at the targets (its base-frame pose σ; the frame's rotation
        leaves a per-axis σ of a round error as it is). A one-point instrument reads no φ: nothing
        measured it, so its σ is NaN (:func:`unread_as_nan`), not a number no data stands behind.
        ``approach``: passed to a direction-dependent inner model."""
        base = self.to_base(target_poses, frame)
        if getattr(self.inner, "direction_dependent", False):
            sigma = self.inner.predict_sigma(base, approach=approach)
        else:
            sigma = self.inner.predict_sigma(base)
        return unread_as_nan(sigma, self.instrument)

    def save(self, path: str | os.PathLike) -> object:
        return self.inner.save(path, instrument=instrument_record(self.instrument, self.registration))
