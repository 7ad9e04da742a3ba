"""Robot description files (SPEC §11): the nominal geometry of any planar n-RRR positioner.

A robot is ``n >= 3`` RRR chains between a static base and a moving platform. Chain n has
its base joint O_n, its platform joint C_n = M + r_n e(b_n + phi), a driving link O_n B_n of
length L1_n (the actuated joint at O_n), a follower link B_n C_n of length L2_n, a working
mode (+1: B_n counter-clockwise of the ray O_n -> C_n) and a relative servo stiffness k_n.
n = 3 is the non-redundant 3RRR; n >= 4 is redundantly actuated.

The file is TOML (``tomllib``; ``tomli`` on Python 3.10)::

    name = "paper-4rrr"
    [[chains]]
    base_xy_mm = [282.842712474619, 282.84271247461896]
    platform_radius_mm = 112.0
    platform_angle_deg = 45.0
    L1_mm = 245.0
    L2_mm = 242.0
    mode = 1
    stiffness = 1.0          # optional
    [workspace]              # optional, the paper's values by default
    half_width_mm = 80.0
    calibration_half_width_mm = 60.0
    phi_half_range_deg = 10.0

A file that cannot describe a robot is refused with one line naming the key or chain.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from fourrrr.errors import InputError, PathError
from fourrrr.io.toml_values import load_toml, toml_number, toml_string
from fourrrr.model.robot_checks import check_robot

MIN_CHAINS = 3  # fewer chains cannot hold a planar platform's 3 DOF [-]
MAX_CHAINS = 16  # bound on a file's chain count: far past any planar positioner [-]
MAX_LENGTH_MM = 1e4  # a link or radius beyond 10 m is no planar positioner's [mm]
MAX_ROBOT_FILE_BYTES = 1 << 20  # a robot file larger than 1 MiB is not a robot file [bytes]
ROBOT_FILES_PACKAGE = "fourrrr.model"
ROBOT_FILES_FOLDER = "robot_files"
#: The shipped robot description files by name (a new shipped robot: a TOML file and a line here).
ROBOT_FILES: dict[str, str] = {
    "paper-4rrr": "paper-4rrr.toml",
    "3rrr-120": "3rrr-120.toml",
    "4rrr-asym": "4rrr-asym.toml",
}
PAPER_ROBOT = "paper-4rrr"

_CHAIN_KEYS = ("base_xy_mm", "platform_radius_mm", "platform_angle_deg", "L1_mm", "L2_mm", "mode")
_CHAIN_OPTIONAL = ("stiffness",)
_TOP_KEYS = ("name", "chains", "workspace")
MAX_NAME_CHARS = 200  # a robot's or an instrument's name: a label, not a document [characters]
_WORKSPACE_DEFAULTS: dict[str, float] = {
    "half_width_mm": 80.0,
    "calibration_half_width_mm": 60.0,
    "phi_half_range_deg": 10.0,
}


@dataclass(frozen=True)
class Workspace:
    """The study square |x|, |y| <= half_width_mm at phi = 0, the calibration square inside it,
    and the orientation range of phi-varied plans [mm, mm, deg]."""

    half_width_mm: float = 80.0
    calibration_half_width_mm: float = 60.0
    phi_half_range_deg: float = 10.0


@dataclass(frozen=True)
class ChainSpec:
    """One RRR chain as the file gives it [mm, deg, -]."""

    base_xy_mm: tuple[float, float]
    platform_radius_mm: float
    platform_angle_deg: float
    L1_mm: float
    L2_mm: float
    mode: int = 1
    stiffness: float = 1.0


class RobotDescription:
    """The nominal geometry of a planar n-RRR robot (immutable; equal when the numbers are equal).

    Per-chain arrays (read-only): ``base`` (n, 2) [mm], ``radius`` (n,) [mm], ``angle`` (n,) [rad],
    ``L1``, ``L2`` (n,) [mm], ``mode`` (n,) [+1 or -1], ``stiffness`` (n,) [relative, mean 1 not
    required]. ``sha256`` hashes the numbers (not the name or the file's formatting).
    """

    def __init__(self, name: str, chains: tuple[ChainSpec, ...], workspace: Workspace | None = None) -> None:
        self.name = str(name)
        self.chains = tuple(chains)
        self.workspace = workspace or Workspace()
        n = len(self.chains)
        if not MIN_CHAINS <= n <= MAX_CHAINS:
            raise InputError(f"chains: a planar n-RRR robot has {MIN_CHAINS} to {MAX_CHAINS} chains, got {n}")
        arrays = {
            "base": np.array([c.base_xy_mm for c in self.chains], dtype=np.float64).reshape(n, 2),
            "radius": np.array([c.platform_radius_mm for c in self.chains], dtype=np.float64),
            "angle": np.radians(np.array([c.platform_angle_deg for c in self.chains], dtype=np.float64)),
            "L1": np.array([c.L1_mm for c in self.chains], dtype=np.float64),
            "L2": np.array([c.L2_mm for c in self.chains], dtype=np.float64),
            "mode": np.array([float(c.mode) for c in self.chains]),
            "stiffness": np.array([c.stiffness for c in self.chains], dtype=np.float64),
        }
        for key, arr in arrays.items():
            arr.setflags(write=False)
            setattr(self, key, arr)
        self.base: npt.NDArray[np.float64]
        self.radius: npt.NDArray[np.float64]
        self.angle: npt.NDArray[np.float64]
        self.L1: npt.NDArray[np.float64]
        self.L2: npt.NDArray[np.float64]
        self.mode: npt.NDArray[np.float64]
        self.stiffness: npt.NDArray[np.float64]
        self.sha256 = hashlib.sha256(json.dumps(self._numbers(), sort_keys=True).encode()).hexdigest()
        # read in every iteration of forward's solvers (a single move's too): computed once
        self._arc_mm_per_rad = float(np.mean(self.radius))
        self._home: dict[int, npt.NDArray[np.float64]] = {}

    # --- identity --------------------------------------------------------------------------
    @property
    def n_chains(self) -> int:
        return len(self.chains)

    @property
    def n_params(self) -> int:
        """7 error parameters per chain (SPEC §2)."""
        return 7 * self.n_chains

    @property
    def orientation_arc_mm_per_rad(self) -> float:
        """Where a pose error's phi is weighed with its x, y: as the arc it sweeps on the platform
        circle, the mean platform radius [mm/rad] (112 for the paper's robot)."""
        return self._arc_mm_per_rad

    def _numbers(self) -> dict[str, Any]:
        d = self.to_dict()
        del d["name"]
        return d

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, RobotDescription):
            return NotImplemented
        return self.sha256 == other.sha256

    def __hash__(self) -> int:
        return hash(self.sha256)

    def __repr__(self) -> str:
        return f"RobotDescription({self.name!r}, {self.n_chains} chains, sha256 {self.sha256[:12]})"

    def __reduce__(self) -> tuple:
        return (robot_from_dict, (self.to_dict(),))

    def home_alpha(self, mode: int = 1) -> npt.NDArray[np.float64]:
        """Link angles of the nominal robot at home, shape (n,) [rad]: the reference every chain's
        angle is unwrapped to (within pi of it). ``mode=-1`` flips every chain's working mode."""
        if mode not in self._home:
            c = self.base_to_home()
            dist = np.linalg.norm(c, axis=1)
            cos_arg = (self.L1**2 + dist**2 - self.L2**2) / (2 * self.L1 * dist)
            ref = np.arctan2(c[:, 1], c[:, 0]) + mode * self.mode * np.arccos(cos_arg)
            ref.setflags(write=False)
            self._home[mode] = ref
        return self._home[mode]

    def base_to_home(self) -> npt.NDArray[np.float64]:
        """C_n - O_n at the home pose (0, 0, 0), shape (n, 2) [mm]."""
        return self.radius[:, None] * np.stack([np.cos(self.angle), np.sin(self.angle)], axis=1) - self.base

    # --- serialisation ---------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form, the file's keys (a model file records it)."""
        return {
            "name": self.name,
            "chains": [
                {
                    "base_xy_mm": [float(c.base_xy_mm[0]), float(c.base_xy_mm[1])],
                    "platform_radius_mm": float(c.platform_radius_mm),
                    "platform_angle_deg": float(c.platform_angle_deg),
                    "L1_mm": float(c.L1_mm),
                    "L2_mm": float(c.L2_mm),
                    "mode": int(c.mode),
                    "stiffness": float(c.stiffness),
                }
                for c in self.chains
            ],
            "workspace": {
                "half_width_mm": float(self.workspace.half_width_mm),
                "calibration_half_width_mm": float(self.workspace.calibration_half_width_mm),
                "phi_half_range_deg": float(self.workspace.phi_half_range_deg),
            },
        }

    def to_toml(self) -> str:
        """The description as a robot file (floats written to round-trip exactly)."""
        lines = [f"name = {toml_string(self.name)}", ""]
        for c in self.to_dict()["chains"]:
            lines.append("[[chains]]")
            lines.append(f"base_xy_mm = [{c['base_xy_mm'][0]!r}, {c['base_xy_mm'][1]!r}]")
            for key in ("platform_radius_mm", "platform_angle_deg", "L1_mm", "L2_mm"):
                lines.append(f"{key} = {c[key]!r}")
            lines.append(f"mode = {c['mode']}")
            lines.append(f"stiffness = {c['stiffness']!r}")
            lines.append("")
        lines.append("[workspace]")
        for key, value in self.to_dict()["workspace"].items():
            lines.append(f"{key} = {value!r}")
        return "\n".join(lines) + "\n"


# --- parsing ------------------------------------------------------------------------------
def _length(value: Any, where: str) -> float:
    v = toml_number(value, where)
    if not 0.0 < v <= MAX_LENGTH_MM:
        raise InputError(f"{where}: must be a positive length up to {MAX_LENGTH_MM:g} mm, got {value!r}")
    return v


def _chain(raw: Any, i: int) -> ChainSpec:
    where = f"chains[{i + 1}]"
    if not isinstance(raw, dict):
        raise InputError(f"{where}: expected a [[chains]] table, got {type(raw).__name__}")
    unknown = sorted(set(raw) - set(_CHAIN_KEYS) - set(_CHAIN_OPTIONAL))
    if unknown:
        raise InputError(f"{where}: unknown key {unknown[0]!r}; a chain has {', '.join(_CHAIN_KEYS + _CHAIN_OPTIONAL)}")
    for key in _CHAIN_KEYS:
        if key not in raw:
            raise InputError(f"{where}: missing key {key!r}")
    base = raw["base_xy_mm"]
    if not isinstance(base, list) or len(base) != 2:
        raise InputError(f"{where}.base_xy_mm: expected [x, y] in mm, got {base!r}")
    bx, by = (toml_number(v, f"{where}.base_xy_mm") for v in base)
    if max(abs(bx), abs(by)) > MAX_LENGTH_MM:
        raise InputError(f"{where}.base_xy_mm: |x|, |y| must be at most {MAX_LENGTH_MM:g} mm, got {base!r}")
    mode = raw["mode"]
    if isinstance(mode, bool) or not isinstance(mode, int) or mode not in (1, -1):  # SPEC: the integer, not 1.0
        raise InputError(f"{where}.mode: the working mode is +1 or -1, got {mode!r}")
    angle = toml_number(raw["platform_angle_deg"], f"{where}.platform_angle_deg")
    if abs(angle) > 360.0:
        raise InputError(f"{where}.platform_angle_deg: must be within ±360°, got {angle!r}")
    stiffness = toml_number(raw.get("stiffness", 1.0), f"{where}.stiffness")
    if stiffness <= 0:
        raise InputError(f"{where}.stiffness: a relative servo stiffness must be positive, got {stiffness!r}")
    return ChainSpec(
        base_xy_mm=(bx, by),
        platform_radius_mm=_length(raw["platform_radius_mm"], f"{where}.platform_radius_mm"),
        platform_angle_deg=angle,
        L1_mm=_length(raw["L1_mm"], f"{where}.L1_mm"),
        L2_mm=_length(raw["L2_mm"], f"{where}.L2_mm"),
        mode=int(mode),
        stiffness=stiffness,
    )


def _workspace(raw: Any) -> Workspace:
    if raw is None:
        return Workspace()
    if not isinstance(raw, dict):
        raise InputError(f"workspace: expected a [workspace] table, got {type(raw).__name__}")
    unknown = sorted(set(raw) - set(_WORKSPACE_DEFAULTS))
    if unknown:
        raise InputError(f"workspace: unknown key {unknown[0]!r}; it has {', '.join(_WORKSPACE_DEFAULTS)}")
    values = {k: raw.get(k, v) for k, v in _WORKSPACE_DEFAULTS.items()}
    ws = Workspace(
        half_width_mm=_length(values["half_width_mm"], "workspace.half_width_mm"),
        calibration_half_width_mm=_length(values["calibration_half_width_mm"], "workspace.calibration_half_width_mm"),
        phi_half_range_deg=toml_number(values["phi_half_range_deg"], "workspace.phi_half_range_deg"),
    )
    if ws.calibration_half_width_mm > ws.half_width_mm:
        raise InputError(
            f"workspace.calibration_half_width_mm: {ws.calibration_half_width_mm:g} mm is larger than "
            f"half_width_mm = {ws.half_width_mm:g} mm; the calibration square lies inside the study square"
        )
    if not 0.0 <= ws.phi_half_range_deg <= 90.0:
        raise InputError(f"workspace.phi_half_range_deg: must be in [0, 90], got {ws.phi_half_range_deg:g}")
    return ws


def parse_robot(data: Any, source: str = "robot") -> RobotDescription:
    """A description from a parsed TOML/JSON mapping; errors name ``source`` and the key or chain."""
    try:
        if not isinstance(data, dict):
            raise InputError(f"expected a table of keys, got {type(data).__name__}")
        unknown = sorted(set(data) - set(_TOP_KEYS))
        if unknown:
            raise InputError(f"unknown key {unknown[0]!r}; a robot file has {', '.join(_TOP_KEYS)}")
        if "chains" not in data:
            raise InputError("missing key 'chains' (one [[chains]] table per chain)")
        name = data.get("name", "robot")
        if not isinstance(name, str) or not name.strip() or len(name) > MAX_NAME_CHARS:
            raise InputError(f"name: expected text of 1 to {MAX_NAME_CHARS} characters, got {repr(name)[:60]}")
        try:
            name.encode("utf-8")
        except UnicodeEncodeError:
            raise InputError(f"name: not valid Unicode text, got {name!r}") from None
        raw_chains = data["chains"]
        if not isinstance(raw_chains, list):
            raise InputError("chains: expected [[chains]] tables")
        if not MIN_CHAINS <= len(raw_chains) <= MAX_CHAINS:
            raise InputError(
                f"chains: a planar n-RRR robot has {MIN_CHAINS} to {MAX_CHAINS} chains, got {len(raw_chains)}"
            )
        chains = tuple(_chain(c, i) for i, c in enumerate(raw_chains))
        robot = RobotDescription(name, chains, _workspace(data.get("workspace")))
        check_robot(robot)
        return robot
    except InputError as exc:
        raise InputError(f"{source}: {exc}") from None


def robot_from_dict(data: Any) -> RobotDescription:
    """Inverse of :meth:`RobotDescription.to_dict` (a model file's recorded robot)."""
    return parse_robot(data, "robot description")


def parse_robot_toml(text: str, source: str = "robot file") -> RobotDescription:
    """A description from TOML text."""
    return parse_robot(load_toml(text, source), source)


def read_robot_file(path: str | Path) -> RobotDescription:
    """Read and check a robot description file (regular file, at most 1 MiB, UTF-8 TOML)."""
    from fourrrr.io.files import read_input_bytes

    p = Path(path)
    raw = read_input_bytes(p, "robot file", MAX_ROBOT_FILE_BYTES)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise InputError(f"robot file {p}: not UTF-8 text") from None
    return parse_robot_toml(text, f"robot file {p}")


@functools.cache
def shipped_robot(name: str) -> RobotDescription:
    """A robot description shipped with fourrrr, by name (``ROBOT_FILES``)."""
    if name not in ROBOT_FILES:
        raise InputError(f"unknown robot {name!r}; shipped robots: {', '.join(ROBOT_FILES)} (or give a .toml path)")
    text = (resources.files(ROBOT_FILES_PACKAGE) / ROBOT_FILES_FOLDER / ROBOT_FILES[name]).read_text("utf-8")
    return parse_robot_toml(text, f"shipped robot {name}")


def paper_robot() -> RobotDescription:
    """The paper's 4RRR (SPEC §1), the embedded default robot."""
    return shipped_robot(PAPER_ROBOT)


#: The paper's 4RRR (SPEC §1): the default of every ``robot`` parameter below the edges (the CLI,
#: the envs, the training scripts), which resolve a name or a file once, with :func:`load_robot`.
DEFAULT_ROBOT: RobotDescription = paper_robot()


def expect_robot(robot: object, where: str) -> RobotDescription:
    """``robot`` itself, if it is a :class:`RobotDescription`; else a TypeError naming ``where`` and the
    one function that turns a shipped name or a robot file into one."""
    if isinstance(robot, RobotDescription):
        return robot
    raise TypeError(
        f"{where}: robot must be a RobotDescription, got {type(robot).__name__} {robot!r} "
        f"(fourrrr.load_robot(name_or_path) reads a shipped robot or a robot file)"
    )


def load_robot(name_or_path: str | Path | RobotDescription | None) -> RobotDescription:
    """The one resolver of a robot argument, for the edges (the CLI, the envs, the training scripts): a
    shipped name, a ``.toml`` path or a description (None: the paper's robot)."""
    if name_or_path is None:
        return paper_robot()
    if isinstance(name_or_path, RobotDescription):
        return name_or_path
    key = str(name_or_path)
    if key in ROBOT_FILES:
        return shipped_robot(key)
    if not Path(key).exists() and Path(key).suffix != ".toml" and os.sep not in key:
        # a bare name that is neither a shipped robot nor a file: most likely a mistyped name
        raise PathError(f"{key}: no such robot file, and not a shipped robot ({', '.join(ROBOT_FILES)})")
    return read_robot_file(key)


def robot_text(robot: RobotDescription) -> str:
    """The robot file a description came from (a shipped file's own text), else :meth:`to_toml`."""
    for name in ROBOT_FILES:
        if shipped_robot(name) == robot:
            return (resources.files(ROBOT_FILES_PACKAGE) / ROBOT_FILES_FOLDER / ROBOT_FILES[name]).read_text("utf-8")
    return robot.to_toml()
