"""The options of ``FourRRR-v0`` and ``PlanarRRR-v0``: their defaults, their checks, and what they
build (the robot cell, the base compensator). The observation and reward definitions are the
library's (:mod:`fourrrr.rl.spaces`)."""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from fourrrr.compensation import Compensator, load_compensator
from fourrrr.errors import InputError
from fourrrr.measure import RobotCell, SimulatedCell, simulated_cell
from fourrrr.model import Geometry
from fourrrr.model.description import DEFAULT_ROBOT, RobotDescription
from fourrrr.rl.policy import robot_of_compensator
from fourrrr.rl.spaces import EPISODE_LENGTH, REWARD_SHAPES, RobotSpaces
from fourrrr.robots import BACKENDS, NO_BACKLASH_PRESET, PRESETS

# The env's own defaults: a correction and a reward unit at the level of the paper's calibrated
# robot. ``fourrrr.rl.RLTrainConfig`` trains on top of a far better base with smaller ones.
DEFAULT_ACTION_SCALE_RAD = 2e-3  # joint correction at |action| = 1 (≈ 0.5 mm at the elbow, L1 = 245 mm) [rad]
DEFAULT_REWARD_SCALE_MM = 0.1  # reward -1 per 0.1 mm of weighted error (the paper's calibrated level) [mm]
RENDER_ERROR_GAIN = 1000.0  # default magnification of the drawn pose error [-]
RENDER_SIZE_PX = 400  # default side of the rgb_array image [px]
MIN_RENDER_SIZE_PX, MAX_RENDER_SIZE_PX = 64, 4096  # allowed image side [px]

RANDOMIZE = ("none", "geometry")
DRIFTS = ("none", "thermal")  # the robot does not change / fourrrr.robots.thermal's expansion
RENDER_MODES = ("rgb_array", "human")


@dataclass(frozen=True)
class EnvOptions:
    """Every option of ``PlanarRRR-v0`` and ``FourRRR-v0`` but ``robot``, declared once: its name,
    type and default (the envs' class docstrings say what each does; :func:`check_options` checks
    them against the robot). ``workspace_half_width_mm`` None: the robot's calibration square."""

    # The paper's robot without its dead band: FourRRR-v0's seeded episodes never change. The paper
    # preset (with it) is preset="paper", registered as FourRRR-Backlash-v0.
    preset: str = NO_BACKLASH_PRESET
    backend: str = "pymunk"
    randomize: str = "none"
    geometry: Geometry | None = None
    nongeometric: bool = True
    tracker_noise: bool = True
    episode_length: int = EPISODE_LENGTH
    action_scale_rad: float = DEFAULT_ACTION_SCALE_RAD
    base_compensator: Compensator | str | os.PathLike | None = None
    workspace_half_width_mm: float | None = None
    phi_half_range_deg: float = 0.0
    reward_scale_mm: float = DEFAULT_REWARD_SCALE_MM
    preload_penalty: float = 0.0
    reward_shape: str = "linear"
    cell: RobotCell | None = None
    render_mode: str | None = None
    render_error_gain: float = RENDER_ERROR_GAIN
    render_size_px: int = RENDER_SIZE_PX
    instrument: Any = None  # an Instrument, a shipped name or an instrument file; None: the paper's tracker
    instrument_setup_seed: int = 0
    drift: str = "none"
    observe_error: bool = False

    @classmethod
    def of(cls, options: dict[str, Any], env_id: str, takes_robot: bool = True) -> EnvOptions:
        """The options given to ``env_id``; an unknown name is one line listing the known ones."""
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(options) - set(names))
        if unknown:
            known = ", ".join((["robot"] if takes_robot else []) + names)
            raise TypeError(f"{env_id} has no option {unknown[0]!r}; its options: {known}")
        return cls(**options)


def display_available() -> bool:
    """Whether a window can be opened (for ``render_mode="human"``)."""
    if sys.platform in ("win32", "darwin"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _robot_line(robot: RobotDescription) -> str:
    return f"robot {robot.name!r} (sha256 {robot.sha256[:16]})"


def check_options(
    spaces: RobotSpaces,
    *,
    preset: str,
    backend: str,
    randomize: str,
    geometry: Any,
    cell: Any,
    episode_length: Any,
    action_scale_rad: float,
    reward_scale_mm: float,
    workspace_half_width_mm: float,
    phi_half_range_deg: float,
    preload_penalty: float,
    reward_shape: str,
    render_mode: str | None,
    render_error_gain: float,
    render_size_px: Any,
    drift: str = "none",
    observe_error: Any = False,
    **_: Any,
) -> None:
    """Refuse a bad combination of the env's arguments for the robot of ``spaces`` (InputError, or
    TypeError for a wrong type); the target square and phi range stay within the robot's study workspace."""
    robot = spaces.robot
    if preset not in PRESETS:
        raise InputError(f"preset must be one of {', '.join(PRESETS)}, got {preset!r}")
    if backend not in BACKENDS:
        raise InputError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if reward_shape not in REWARD_SHAPES:
        raise InputError(f"reward_shape must be one of {', '.join(REWARD_SHAPES)}, got {reward_shape!r}")
    if randomize not in RANDOMIZE:
        raise InputError(f"randomize must be one of {', '.join(RANDOMIZE)}, got {randomize!r}")
    if not isinstance(drift, str) or drift not in DRIFTS:
        raise InputError(f"drift must be one of {', '.join(DRIFTS)}, got {drift!r}")
    if drift != "none" and cell is not None:
        raise InputError("cell is a given robot: drift does not apply to it (a real robot drifts by itself)")
    if not isinstance(observe_error, (bool, np.bool_)):
        raise TypeError(f"observe_error: expected True or False, got {type(observe_error).__name__}")
    if randomize == "geometry" and preset == "nominal":
        raise InputError(
            "randomize='geometry' needs a preset with tolerances; 'nominal' has none (use 'paper' or 'paper-no-backlash')"
        )
    if randomize == "geometry" and geometry is not None:
        raise InputError("geometry fixes the robot, randomize='geometry' draws one per reset: pass one of them")
    if geometry is not None and not isinstance(geometry, Geometry):
        raise TypeError(f"geometry: expected a fourrrr.Geometry, got {type(geometry).__name__}")
    if geometry is not None and geometry.robot != robot:
        raise InputError(f"geometry is one of {_robot_line(geometry.robot)}, the env's is {_robot_line(robot)}")
    if cell is not None:
        if not isinstance(cell, RobotCell):
            raise TypeError(
                f"cell: expected a fourrrr.measure.cell.RobotCell (with move() and reset()), got {type(cell).__name__}"
            )
        if randomize != "none" or geometry is not None:
            raise InputError("cell is a given robot: randomize and geometry do not apply to it")
        cell_geometry = getattr(cell, "geometry", None)
        if isinstance(cell_geometry, Geometry) and cell_geometry.robot != robot:
            raise InputError(
                f"cell is a robot of {_robot_line(cell_geometry.robot)}, the env's is {_robot_line(robot)}"
            )
    integral = (
        isinstance(episode_length, (int, float, np.integer, np.floating))
        and not isinstance(episode_length, bool)
        and math.isfinite(episode_length)  # NaN and inf: no integer (int() of them raised a bare ValueError)
        and int(episode_length) == episode_length
    )
    if not integral or episode_length < 1:
        raise InputError(f"episode_length must be an integer >= 1, got {episode_length!r}")
    for name, v in (("action_scale_rad", action_scale_rad), ("reward_scale_mm", reward_scale_mm)):
        if not (np.isfinite(v) and v > 0):
            raise InputError(f"{name} must be finite and > 0, got {v!r}")
    max_mm, max_deg = spaces.max_workspace_half_width_mm, spaces.max_phi_half_range_deg
    if not (np.isfinite(workspace_half_width_mm) and 0 < workspace_half_width_mm <= max_mm):
        raise InputError(f"workspace_half_width_mm must be in (0, {max_mm:g}] mm, got {workspace_half_width_mm!r}")
    if not (np.isfinite(phi_half_range_deg) and 0 <= phi_half_range_deg <= max_deg):
        raise InputError(f"phi_half_range_deg must be in [0, {max_deg:g}]°, got {phi_half_range_deg!r}")
    for name, v in (("preload_penalty", preload_penalty), ("render_error_gain", render_error_gain)):
        if not (np.isfinite(v) and v >= 0):
            raise InputError(f"{name} must be finite and >= 0, got {v!r}")
    if render_mode is not None and render_mode not in RENDER_MODES:
        raise InputError(f"render_mode must be None, 'rgb_array' or 'human', got {render_mode!r}")
    if render_mode == "human" and not display_available():
        raise RuntimeError(
            "render_mode='human' needs a display (DISPLAY / WAYLAND_DISPLAY is not set); "
            "use render_mode='rgb_array' and save or show the frames yourself"
        )
    if int(render_size_px) != render_size_px or not MIN_RENDER_SIZE_PX <= render_size_px <= MAX_RENDER_SIZE_PX:
        raise InputError(
            f"render_size_px must be an integer in [{MIN_RENDER_SIZE_PX}, {MAX_RENDER_SIZE_PX}], got {render_size_px!r}"
        )


def parse_action(action: Any, n_chains: int) -> npt.NDArray[np.float64]:
    """An action as ``n_chains`` finite numbers clipped to [-1, 1]; InputError naming the bad entry otherwise."""
    if np.iscomplexobj(action):  # float64 would drop the imaginary part with a warning, not refuse it
        raise InputError(f"action: expected {n_chains} real numbers, got complex values {action!r}")
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"action: expected {n_chains} numbers (shape ({n_chains},)), got {action!r} ({exc})") from None
    if a.shape != (n_chains,):
        raise InputError(f"action: expected shape ({n_chains},), got shape {a.shape}")
    for i in range(n_chains):
        if not math.isfinite(a[i]):
            raise InputError(f"action[{i}] (correction of servo {i + 1}) is {a[i]}, must be finite")
    return np.clip(a, -1.0, 1.0)


def resolve_compensator(base: Any, robot: RobotDescription) -> Compensator | None:
    """The ``base_compensator`` option as an object (None: nominal inverse kinematics); a model of
    another robot than ``robot`` is refused with one line."""
    if base is None or (isinstance(base, str) and base == "none"):
        return None
    if isinstance(base, (str, os.PathLike)):
        return load_compensator(Path(base), robot=robot)
    if not callable(getattr(base, "command", None)):
        raise TypeError(
            f"base_compensator: expected None, 'none', a compensator file or an object with "
            f"command(poses), got {type(base).__name__}"
        )
    base_robot = robot_of_compensator(base)
    if base_robot is not None and base_robot != robot:
        raise InputError(f"base_compensator is a model of {_robot_line(base_robot)}, the env's is {_robot_line(robot)}")
    return base


def build_cell(
    preset: str,
    backend: str,
    *,
    robot_seed: int | None,
    geometry: Geometry | None,
    nongeometric: bool,
    tracker_noise: bool,
    robot: RobotDescription = DEFAULT_ROBOT,
    tracker: Any = None,
) -> SimulatedCell:
    """The simulated cell of the options (``fourrrr.measure.simulated_cell``; ``tracker``: an instrument's reader)."""
    return simulated_cell(
        preset,
        backend,
        robot_seed=robot_seed,
        geometry=geometry,
        nongeometric=nongeometric,
        tracker_noise=tracker_noise,
        robot=robot,
        tracker=tracker,
    )
