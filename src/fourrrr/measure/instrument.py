"""Instrument description files (SPEC §12): what a lab's tracker or camera reads, in which frame.

An instrument reads K points on the platform (reflectors, markers; K = 1..16), each at a nominal
position ``uv_mm`` in the platform frame M-X'Y', in its own frame or the robot's base frame, with
the Gaussian noise ``sigma_mm`` per axis. The tool point is point 1. The file is TOML::

    name = "tracker-2smr"          # free text
    frame = "instrument"           # or "base": the points are in the robot's base frame already
    sigma_mm = [0.0012, 0.0012]    # σ of one measured point per axis (x, y) [mm]
    [[points]]
    uv_mm = [0.0, 0.0]             # point 1, the tool point
    [[points]]
    uv_mm = [100.0, 0.0]

The default is the paper's laser tracker (SPEC §6): two points at (0, 0) and (100, 0) mm, in the
base frame, σ 1.048 / 1.071 µm; its measurement files are those of SPEC §10. A file that cannot
describe an instrument is refused with one line naming the key or point.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from fourrrr.errors import InputError, PathError
from fourrrr.io.toml_values import load_toml, toml_number, toml_string
from fourrrr.model.description import MAX_NAME_CHARS

FloatArray = npt.NDArray[np.float64]

FRAMES = ("base", "instrument")
MAX_POINTS = 16  # more reflectors than this on one platform is no instrument's layout [-]
MAX_MOUNT_MM = 1e3  # a reflector beyond 1 m of the platform centre is not on the platform [mm]
MIN_POINT_SEPARATION_MM = 1.0  # two reflectors closer than this are one place to the instrument [mm]
# σ of one point: at least a nanometre (below, the weights of a fit are the rounding of its residuals)
# and at most 10 mm (a calibration to microns from a 10 mm instrument is not one) [mm]
MIN_SIGMA_MM = 1e-6
MAX_SIGMA_MM = 10.0
MAX_INSTRUMENT_FILE_BYTES = 1 << 20  # an instrument file larger than 1 MiB is not one [bytes]

INSTRUMENT_FILES_PACKAGE = "fourrrr.measure"
INSTRUMENT_FILES_FOLDER = "instrument_files"
#: The shipped instrument files by name (a new shipped instrument: a TOML file and a line here).
INSTRUMENT_FILES: dict[str, str] = {
    "paper-tracker": "paper-tracker.toml",
    "tracker-1smr": "tracker-1smr.toml",
    "tracker-2smr": "tracker-2smr.toml",
    "camera-3marker": "camera-3marker.toml",
}
PAPER_INSTRUMENT = "paper-tracker"

_TOP_KEYS = ("name", "frame", "sigma_mm", "points")
_POINT_KEYS = ("uv_mm",)


class Instrument:
    """A measuring instrument (SPEC §12): ``name``, ``frame`` ("base" or "instrument"), ``sigma_mm``
    (2,) the σ of one measured point per axis [mm], and ``points_uv_mm`` (K, 2) the nominal platform
    coordinates of its K points [mm] (point 1 is the tool point). Immutable; two instruments are
    equal when their numbers and frame are (``sha256``, not the name)."""

    def __init__(
        self, name: str, frame: str, sigma_mm: tuple[float, float], points_uv_mm: tuple[tuple[float, float], ...]
    ):
        self.name = str(name)
        self.frame = str(frame)
        self.sigma_mm = (float(sigma_mm[0]), float(sigma_mm[1]))
        self.points = tuple((float(u), float(v)) for u, v in points_uv_mm)
        self.sha256 = hashlib.sha256(json.dumps(self._numbers(), sort_keys=True).encode()).hexdigest()

    @property
    def n_points(self) -> int:
        """K, the points measured per pose."""
        return len(self.points)

    @property
    def uv_mm(self) -> FloatArray:
        """The nominal platform coordinates of the K points, shape (K, 2) [mm] (a fresh copy)."""
        return np.array(self.points, dtype=np.float64).reshape(-1, 2)

    @property
    def sigma(self) -> FloatArray:
        """σ of one measured point per axis, shape (2,) [mm]."""
        return np.array(self.sigma_mm, dtype=np.float64)

    @property
    def paper_layout(self) -> bool:
        """True for the paper's two points (0, 0) and (100, 0) mm in the base frame (SPEC §6): its
        files are SPEC §10's, with the columns ``m1x_mm..m2y_mm`` (whatever its σ)."""
        return self.frame == "base" and self.points == ((0.0, 0.0), (100.0, 0.0))

    def _numbers(self) -> dict[str, Any]:
        return {"frame": self.frame, "sigma_mm": list(self.sigma_mm), "points": [list(p) for p in self.points]}

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Instrument):
            return NotImplemented
        return self.sha256 == other.sha256

    def __hash__(self) -> int:
        return hash(self.sha256)

    def __repr__(self) -> str:
        return f"Instrument({self.name!r}, {self.frame} frame, K={self.n_points}, sha256 {self.sha256[:12]})"

    def __reduce__(self) -> tuple:
        return (parse_instrument_toml, (self.to_toml(), "instrument"))

    def to_toml(self) -> str:
        """The instrument as an instrument file (floats written to round-trip exactly)."""
        lines = [
            f"name = {toml_string(self.name)}",
            f'frame = "{self.frame}"',
            f"sigma_mm = [{self.sigma_mm[0]!r}, {self.sigma_mm[1]!r}]",
        ]
        for u, v in self.points:
            lines += ["", "[[points]]", f"uv_mm = [{u!r}, {v!r}]"]
        return "\n".join(lines) + "\n"


# --- parsing ------------------------------------------------------------------------------
def _pair(value: Any, where: str) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        raise InputError(f"{where}: expected two numbers [x, y], got {value!r}")
    return toml_number(value[0], f"{where}[0]"), toml_number(value[1], f"{where}[1]")


def _point(raw: Any, k: int) -> tuple[float, float]:
    where = f"points[{k + 1}]"
    if not isinstance(raw, dict):
        raise InputError(f"{where}: expected a [[points]] table, got {raw!r}")
    unknown = sorted(set(raw) - set(_POINT_KEYS))
    if unknown:
        raise InputError(f"{where}: unknown key {unknown[0]!r}; a point has {', '.join(_POINT_KEYS)}")
    if "uv_mm" not in raw:
        raise InputError(f"{where}: missing key 'uv_mm' (its nominal platform coordinates [mm])")
    u, v = _pair(raw["uv_mm"], f"{where}.uv_mm")
    if math.hypot(u, v) > MAX_MOUNT_MM:
        raise InputError(f"{where}.uv_mm: ({u:g}, {v:g}) mm is more than {MAX_MOUNT_MM:g} mm from the platform centre")
    return u, v


def parse_instrument(data: Any, source: str = "instrument") -> Instrument:
    """An instrument from a parsed TOML mapping; errors name ``source`` and the key or point."""
    try:
        if not isinstance(data, dict):
            raise InputError(f"expected a table of keys, got {type(data).__name__}")
        unknown = sorted(set(data) - set(_TOP_KEYS))
        if unknown:
            raise InputError(f"unknown key {unknown[0]!r}; an instrument file has {', '.join(_TOP_KEYS)}")
        for key in _TOP_KEYS:
            if key not in data:
                raise InputError(f"missing key {key!r}")
        name = data["name"]
        if not isinstance(name, str) or not name.strip() or len(name) > MAX_NAME_CHARS:
            raise InputError(f"name: expected text of 1 to {MAX_NAME_CHARS} characters, got {repr(name)[:60]}")
        frame = data["frame"]
        if frame not in FRAMES:
            raise InputError(f"frame: expected one of {', '.join(map(repr, FRAMES))}, got {frame!r}")
        sx, sy = _pair(data["sigma_mm"], "sigma_mm")
        for axis, s in (("x", sx), ("y", sy)):
            if not MIN_SIGMA_MM <= s <= MAX_SIGMA_MM:
                raise InputError(
                    f"sigma_mm ({axis}): must be a positive σ from {MIN_SIGMA_MM:g} to {MAX_SIGMA_MM:g} mm, got {s!r}"
                )
        raw = data["points"]
        if not isinstance(raw, list):
            raise InputError("points: expected [[points]] tables, one per reflector or marker")
        if not 1 <= len(raw) <= MAX_POINTS:
            raise InputError(f"points: an instrument reads 1 to {MAX_POINTS} points, got {len(raw)}")
        points = tuple(_point(p, k) for k, p in enumerate(raw))
        for k in range(len(points)):
            for j in range(k):
                d = math.dist(points[j], points[k])
                if d < MIN_POINT_SEPARATION_MM:
                    raise InputError(
                        f"points[{k + 1}]: uv_mm is {d:.3g} mm from points[{j + 1}], less than "
                        f"{MIN_POINT_SEPARATION_MM:g} mm: two reflectors at one place"
                    )
        return Instrument(name, frame, (sx, sy), points)
    except InputError as exc:
        raise InputError(f"{source}: {exc}") from None


def parse_instrument_toml(text: str, source: str = "instrument file") -> Instrument:
    """An instrument from TOML text."""
    return parse_instrument(load_toml(text, source), source)


def read_instrument_file(path: str | os.PathLike) -> Instrument:
    """Read and check an instrument file (a regular file, at most 1 MiB, UTF-8 TOML)."""
    from fourrrr.io.files import read_input_bytes

    p = Path(path)
    raw = read_input_bytes(p, "instrument file", MAX_INSTRUMENT_FILE_BYTES)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise InputError(f"instrument file {p}: not UTF-8 text") from None
    return parse_instrument_toml(text, f"instrument file {p}")


def _shipped_text(name: str) -> str:
    return (resources.files(INSTRUMENT_FILES_PACKAGE) / INSTRUMENT_FILES_FOLDER / INSTRUMENT_FILES[name]).read_text(
        "utf-8"
    )


@functools.cache
def shipped_instrument(name: str) -> Instrument:
    """An instrument shipped with fourrrr, by name (``INSTRUMENT_FILES``)."""
    if name not in INSTRUMENT_FILES:
        raise InputError(
            f"unknown instrument {name!r}; shipped instruments: {', '.join(INSTRUMENT_FILES)} (or give a .toml path)"
        )
    return parse_instrument_toml(_shipped_text(name), f"shipped instrument {name}")


#: The paper's laser tracker (SPEC §6): the default of every ``instrument`` parameter.
DEFAULT_INSTRUMENT: Instrument = shipped_instrument(PAPER_INSTRUMENT)


def load_instrument(name_or_path: str | os.PathLike | Instrument | None) -> Instrument:
    """The one resolver of an instrument argument, for the edges (the CLI, the envs, the training
    scripts): a shipped name, a ``.toml`` path or an instrument (None: the paper's tracker)."""
    if name_or_path is None:
        return DEFAULT_INSTRUMENT
    if isinstance(name_or_path, Instrument):
        return name_or_path
    key = os.fspath(name_or_path)
    if key in INSTRUMENT_FILES:
        return shipped_instrument(key)
    if not Path(key).exists() and Path(key).suffix != ".toml" and os.sep not in key:
        raise PathError(f"{key}: no such instrument file, and not a shipped instrument ({', '.join(INSTRUMENT_FILES)})")
    return read_instrument_file(key)


def expect_instrument(instrument: object, where: str) -> Instrument:
    """``instrument`` itself, if it is an :class:`Instrument`; else a TypeError naming ``where`` and
    the one function that turns a name or a file into one."""
    if isinstance(instrument, Instrument):
        return instrument
    raise TypeError(
        f"{where}: instrument must be an Instrument, got {type(instrument).__name__} {instrument!r} "
        f"(fourrrr.load_instrument(name_or_path) reads a shipped instrument or an instrument file)"
    )


def instrument_text(instrument: Instrument) -> str:
    """The instrument file an instrument came from (a shipped file's own text), else :meth:`Instrument.to_toml`."""
    for name in INSTRUMENT_FILES:
        if shipped_instrument(name) == instrument:
            return _shipped_text(name)
    return instrument.to_toml()


def point_columns(instrument: Instrument) -> tuple[str, ...]:
    """The measured-point columns of a measurement CSV read with ``instrument``: SPEC §10's
    ``m1x_mm,m1y_mm,m2x_mm,m2y_mm`` for the paper's layout, else ``p1x_mm,p1y_mm,..,pKx_mm,pKy_mm``."""
    if instrument.paper_layout:
        return ("m1x_mm", "m1y_mm", "m2x_mm", "m2y_mm")
    return tuple(f"p{k}{axis}_mm" for k in range(1, instrument.n_points + 1) for axis in "xy")
