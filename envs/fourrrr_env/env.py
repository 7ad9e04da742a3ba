"""``FourRRR-v0``: learn a joint-space correction on top of a base compensator of the 4RRR.

See :class:`FourRRREnv`. The robot behind the env is any :class:`fourrrr.measure.cell.RobotCell`
(default: the pymunk simulator measured by a simulated laser tracker), so the same env
runs on a real robot's driver.
"""

from __future__ import annotations

import functools
import math
import os
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import numpy.typing as npt
from gymnasium import spaces

from fourrrr.measure.cell import RobotCell, SimulatedCell, optional_attribute, restores_failed_move
from fourrrr.compensation import Compensator, load as load_compensator
from fourrrr.model.geometry import L3_MM, N_CHAINS, Geometry
from fourrrr.model.kinematics import inverse
from fourrrr.measure import LaserTracker, pose_from_points
from fourrrr.model.nongeometric import NonGeometric
from fourrrr.robots.presets import PRESETS, robot_spec
from fourrrr.robots.analytic import AnalyticRobot
from fourrrr.errors import InputError

FloatArray = npt.NDArray[np.float64]

# --- physical constants and scales ------------------------------------------------------
ORIENTATION_WEIGHT_MM_PER_RAD = L3_MM  # phi error counts as its arc on the platform circle, L3 = 112 [mm/rad]
REWARD_SCALE_MM = 0.1  # default reward scale: -1 per 0.1 mm of weighted error (the paper's calibrated level) [mm]
ACTION_SCALE_RAD = 2e-3  # default joint correction at |action| = 1 (≈ 0.5 mm at the elbow, L1 = 245 mm) [rad]
WORKSPACE_HALF_WIDTH_MM = 60.0  # default target square: the calibration plan's 120 mm square [mm]
MAX_WORKSPACE_HALF_WIDTH_MM = 80.0  # SPEC §1 study workspace, the 160 mm square [mm]
MAX_PHI_HALF_RANGE_DEG = 10.0  # largest target orientation range allowed [deg]
EPISODE_LENGTH = 50  # default number of targets (steps) per episode [-]
RENDER_ERROR_GAIN = 1000.0  # default magnification of the drawn pose error [-]
RENDER_SIZE_PX = 400  # default side of the rgb_array image [px]

# --- observation normalisation (fixed, independent of the options) ----------------------
POSITION_OBS_SCALE_MM = MAX_WORKSPACE_HALF_WIDTH_MM  # x, y slots: x / 80 mm [mm]
PHI_OBS_SCALE_RAD = math.radians(MAX_PHI_HALF_RANGE_DEG)  # phi slots: phi / 10° [rad]
ALPHA_OBS_SCALE_RAD = 0.6  # command slots: (alpha - alpha_home) / 0.6 rad; the 160 mm square, ±10°, needs ≤ 0.51 [rad]
#: Nominal home joint angles, mode +1 (SPEC §1: -81.73°, 8.27°, 98.27°, 188.27°) [rad].
ALPHA_HOME_RAD = inverse(Geometry.nominal(), np.zeros(3))

OBS_NAMES: tuple[str, ...] = ("target_x", "target_y", "target_phi", "prev_target_x", "prev_target_y",
                              "prev_target_phi", "base_cmd_1", "base_cmd_2", "base_cmd_3", "base_cmd_4")
OBS_SCALE = np.array([POSITION_OBS_SCALE_MM, POSITION_OBS_SCALE_MM, PHI_OBS_SCALE_RAD] * 2
                     + [ALPHA_OBS_SCALE_RAD] * N_CHAINS)
OBS_OFFSET = np.concatenate([np.zeros(6), ALPHA_HOME_RAD])


def normalise_observation(target: npt.ArrayLike, previous: npt.ArrayLike,
                          base_cmd: npt.ArrayLike) -> npt.NDArray[np.float32]:
    """The observation of moves to ``target`` (..., 3) [mm, mm, rad] from ``previous`` (..., 3)
    commanded by the base at ``base_cmd`` (..., 4) [rad]: shape (..., 10), float32, in [-1, 1].
    The one definition: the env and the policy compensator (``fourrrr.rl``) both call it."""
    raw = np.concatenate([np.asarray(target, dtype=np.float64), np.asarray(previous, dtype=np.float64),
                          np.asarray(base_cmd, dtype=np.float64)], axis=-1)
    return np.clip((raw - OBS_OFFSET) / OBS_SCALE, -1.0, 1.0).astype(np.float32)


BACKENDS = ("pymunk", "analytic")
RANDOMIZE = ("none", "geometry")
REWARD_SHAPES = ("linear", "squared", "quadratic")
HOME_POSE = np.zeros(3)  # [mm, mm, rad]


def display_available() -> bool:
    """Whether a window can be opened (for ``render_mode="human"``)."""
    if sys.platform in ("win32", "darwin"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


@functools.lru_cache(maxsize=64)
def _chain_constants(geometry: Geometry) -> tuple[tuple[float, ...], ...]:
    """Per chain (XO, YO, L1, L2, L3, beta) as plain floats [mm, rad]."""
    return tuple((float(geometry.base[n, 0]), float(geometry.base[n, 1]), float(geometry.L1[n]),
                  float(geometry.L2[n]), float(geometry.L3[n]), float(geometry.beta[n])) for n in range(N_CHAINS))


def internal_force_direction(geometry: Geometry, pose: npt.ArrayLike) -> FloatArray:
    """Unit vector n (4,) spanning the null space of Jᵀ, J = ``kinematics.servo_jacobian`` at ``pose``.

    Jᵀ maps servo torques to the generalized force on the platform (virtual work,
    τ·δα = F·δX), so torques along n push on nothing: they are the internal force
    (preload) of the redundant robot. The same n spans the null space of the pose map
    δX = (JᵀJ)⁻¹Jᵀ δα: a joint correction along n changes the preload, not the pose (to first
    order). Sign: n[0] > 0. Computed as the generalized cross product (signed 3×3 minors) of
    the three columns of J, in plain floats (~15 µs).
    """
    x, y, phi = (float(v) for v in np.asarray(pose, dtype=np.float64))
    rows = []
    for ox, oy, l1, l2, l3, beta in _chain_constants(geometry):
        gamma = beta + phi
        cx, cy = x + l3 * math.cos(gamma), y + l3 * math.sin(gamma)
        dx, dy = cx - ox, cy - oy
        dist = math.hypot(dx, dy)
        cos_arg = max(-1.0, min(1.0, (l1 * l1 + dist * dist - l2 * l2) / (2 * l1 * dist)))
        alpha = math.atan2(dy, dx) + math.acos(cos_arg)  # working mode +1
        theta = math.atan2(cy - oy - l1 * math.sin(alpha), cx - ox - l1 * math.cos(alpha))
        s = l1 * math.sin(theta - alpha)
        rows.append((math.cos(theta) / s, math.sin(theta) / s, l3 * math.sin(theta - gamma) / s))

    def det3(a: tuple, b: tuple, c: tuple) -> float:
        return (a[0] * (b[1] * c[2] - b[2] * c[1]) - a[1] * (b[0] * c[2] - b[2] * c[0])
                + a[2] * (b[0] * c[1] - b[1] * c[0]))

    r0, r1, r2, r3 = rows
    v = np.array([det3(r1, r2, r3), -det3(r0, r2, r3), det3(r0, r1, r3), -det3(r0, r1, r2)])
    v /= np.linalg.norm(v)
    return v if v[0] > 0 else -v


class FourRRREnv(gym.Env):
    """
    ## Description

    The 4RRR of Yao et al. (AIP Advances 7, 095009, 2017) is a planar parallel positioner
    with four servo-driven chains for three degrees of freedom (x, y, phi): redundantly
    actuated. Its geometric errors, reducer transmission errors, joint clearance and servo
    noise put the platform up to ~0.4 mm and ~0.3° away from where the nominal model says.

    Each episode is a seeded sequence of target poses, uniform in the square
    ``|x|, |y| <= workspace_half_width_mm`` (orientation uniform in
    ``±phi_half_range_deg``, 0 by default). At each step a **base compensator** (nominal
    inverse kinematics, a saved compensator file, or a compensator object) gives the joint
    command for the current target; the agent adds a bounded joint-space correction; the
    robot moves there and settles (pymunk rigid-body simulation by default), and a laser
    tracker measures two points on the platform (noise 1.05 µm per axis), from which the
    pose follows (SPEC §6, Eq. 12). The agent's job: learn the residual that the base
    compensator leaves, which depends on the target and, through clearance, on the
    direction the robot came from.

    The robot is anything that follows :class:`fourrrr.measure.cell.RobotCell` (``move(alpha_cmd)
    -> (m1, m2)``, ``reset(seed)``), so a lab's driver can replace the simulator (option
    ``cell``). A cell without ``true_pose`` / ``servo_torques_Nm`` gives NaN for those info
    entries; the env still works (``preload_penalty`` then needs to stay 0).

    ## Action Space

    ``Box(-1, 1, (4,), float32)``: the joint correction, in units of ``action_scale_rad``
    (default 2e-3 rad, ≈ 0.5 mm at the elbows). The command sent to the robot is
    ``alpha_cmd = base_cmd + action_scale_rad * action``. Values outside [-1, 1] are
    clipped; a wrongly shaped or non-finite action raises ``ValueError`` naming the index
    and leaves the env untouched (before any move: never a ``MoveError``, see Episode End).

    | Num | Action                          | Min | Max | Unit                      |
    |-----|---------------------------------|-----|-----|---------------------------|
    | 0   | correction of servo 1 (alpha_1) | -1  | 1   | ``action_scale_rad`` rad  |
    | 1   | correction of servo 2 (alpha_2) | -1  | 1   | ``action_scale_rad`` rad  |
    | 2   | correction of servo 3 (alpha_3) | -1  | 1   | ``action_scale_rad`` rad  |
    | 3   | correction of servo 4 (alpha_4) | -1  | 1   | ``action_scale_rad`` rad  |

    Four corrections for three DOF: one direction (the null space of the pose map,
    :func:`internal_force_direction`) changes only the internal force (preload) of the
    robot, visible in ``info["servo_torques_Nm"]`` and ``info["preload_torque_Nm"]``.

    ## Observation Space

    ``Box(-1, 1, (10,), float32)``, fixed normalisations (not tied to the options), each
    slot clipped to [-1, 1]:

    | Num | Observation                          | Min | Max | Unit / normalisation                          |
    |-----|--------------------------------------|-----|-----|-----------------------------------------------|
    | 0   | target x                             | -1  | 1   | x_mm / 80 mm                                  |
    | 1   | target y                             | -1  | 1   | y_mm / 80 mm                                  |
    | 2   | target phi                           | -1  | 1   | phi_rad / radians(10°)                        |
    | 3   | previous target x (where it is now)  | -1  | 1   | x_mm / 80 mm                                  |
    | 4   | previous target y                    | -1  | 1   | y_mm / 80 mm                                  |
    | 5   | previous target phi                  | -1  | 1   | phi_rad / radians(10°)                        |
    | 6   | base command, servo 1                | -1  | 1   | (alpha_1 - (-81.73°)) / 0.6 rad               |
    | 7   | base command, servo 2                | -1  | 1   | (alpha_2 - 8.27°) / 0.6 rad                   |
    | 8   | base command, servo 3                | -1  | 1   | (alpha_3 - 98.27°) / 0.6 rad                  |
    | 9   | base command, servo 4                | -1  | 1   | (alpha_4 - 188.27°) / 0.6 rad                 |

    With the default 60 mm square the target slots stay within ±0.75, the command slots
    within about ±0.55. The previous target of the first step is home (0, 0, 0).

    ## Rewards

    Minus the weighted **measured** pose error at the target (what a real cell can see):

    ``reward = -(|δxy|_mm + 112 mm/rad · |δφ|_rad) / reward_scale_mm - preload_penalty · |τ_int|_Nm``

    with δ = measured pose - target, 112 mm = L3 (an orientation error counts as the arc it
    moves the platform joints), ``reward_scale_mm`` = 0.1 mm by default (-1 per 0.1 mm, the
    level the paper's calibration reaches). ``τ_int = n · τ`` is the servo torque component
    along the unit null vector n of Jᵀ (the internal force; it does not count useful
    positioning torque, which lies in the range of J), n from the nominal model at the
    measured pose. ``preload_penalty`` [1/(N·m)] is 0 by default.

    ``env.unwrapped.reward_for(measured_pose, target_pose, info)`` is this formula, vectorised:
    what a measured pose scores against any target (``fourrrr.rl.parts`` relabels with it);
    ``reward_error(measured_pose, target_pose)`` is the error vector it is a norm of,
    ``(δx, δy, 112 δφ) / reward_scale_mm`` (a learner may regress it: the achieved goal).

    With ``reward_shape="squared"`` the error term is squared, ``-(e / reward_scale_mm)²``.
    With ``reward_shape="quadratic"`` it is the squared Euclidean weighted error,
    ``-(δx² + δy² + (112 δφ)²) / reward_scale_mm²``: its expectation over zero-mean noise is the
    squared systematic error plus a constant (the noise variance), so a learner sees the bias
    undistorted (an absolute value smooths it into a hyperboloid; the "squared" sum of the two
    norms keeps a cross term |δxy| |δφ| that noise biases too).

    ## Starting State

    On reset the cell is reset (robot assembled at home, fresh noise streams seeded from
    the env's ``np_random``) and the robot is moved to the base command of home (0, 0, 0);
    with ``randomize="geometry"`` a new robot of the preset's kind is drawn first
    (``fourrrr.robots.presets.robot_spec(preset, robot_seed)``, ``robot_seed`` from ``np_random``).
    The episode's ``episode_length + 1`` targets are drawn then (the last one is only
    observed, after the final step). Reset ``info`` has the step keys for the home move.

    ## Episode End

    No termination. Truncation after ``episode_length`` steps (default 50); a further
    ``step`` raises ``gymnasium.error.ResetNeeded``.

    **A failed move** (only with a huge ``action_scale_rad``, hundreds of times the default,
    or a broken base compensator) raises a ``fourrrr.robots.analytic.MoveError``, of one of two kinds:

    - ``fourrrr.robots.analytic.UnreachableMoveError``, a ``fourrrr.WorkspaceError`` (so a
      ``ValueError``; ``.chain`` names the chain): the command is out of reach, found before
      anything moves;
    - ``fourrrr.robots.pymunk_robot.SimulationError`` (a ``RuntimeError``; pymunk backend): the rigid-body
      simulation did not settle within its step budget or flew apart (the message names the
      command and the largest servo turn).

    The env is then exactly as if that ``step`` had never been called: the robot (pose,
    pins, servo noise stream), the tracker's stream, the step counter, the previous target,
    the observation and ``np_random`` are those before it, so the next ``step``, like a
    pickled copy, gives bit for bit what it would have given. (The pymunk robot rebuilds its
    world and replays the episode's moves for that, about a settle per step so far.) The
    same holds for any cell that says it restores a failed move
    (``restores_failed_move``, ``fourrrr.measure.cell``). Any other cell (a lab's robot: after a
    fault it is wherever the fault left it) passes its own exception through, and every
    later ``step`` raises ``gymnasium.error.ResetNeeded`` until ``reset``; so does a
    ``step`` after a ``reset`` that raised, or after a move whose result the env refused
    (e.g. tracker points of the wrong shape).

    ## Info

    Every step (and reset): ``step``; ``target_pose`` and ``previous_target_pose`` (the one
    moved from; home for the first step and the reset) (3,) [mm, mm, rad];
    ``base_cmd_rad``, ``correction_rad``, ``alpha_cmd_rad`` (4,) [rad]; ``m1_mm``, ``m2_mm``
    (2,) the tracker points; ``measured_pose`` (3,); ``measured_error_x_mm``,
    ``measured_error_y_mm``, ``measured_error_mm`` (= |δxy|), ``measured_error_phi_deg``
    (signed); ``weighted_error_mm``; ``true_pose`` and ``true_error_x_mm``,
    ``true_error_y_mm``, ``true_error_mm``, ``true_error_phi_deg`` (NaN when the cell has
    no true pose); ``servo_torques_Nm`` (4,) and ``preload_torque_Nm`` (NaN when the cell
    has no torques); ``robot_seed`` (-1 without randomisation).

    ## Arguments

    ```python
    import fourrrr, gymnasium as gym
    env = gym.make("FourRRR-v0", preset="paper", backend="pymunk", episode_length=50)
    ```

    - ``preset``: ``"paper"`` (default; the embedded robot with non-geometric errors) or
      ``"nominal"`` (error-free).
    - ``backend``: ``"pymunk"`` (default; rigid-body simulation) or ``"analytic"``
      (compliant equilibrium, ``fourrrr.robots.analytic.AnalyticRobot``).
    - ``randomize``: ``"none"`` (default; the preset's robot) or ``"geometry"`` (domain
      randomisation: a fresh robot per reset from the preset's tolerances; not for "nominal").
    - ``geometry``: a fixed true :class:`fourrrr.Geometry` instead of the preset's.
    - ``nongeometric``: False switches every non-geometric error off (default True).
    - ``tracker_noise``: False gives an ideal tracker (default True: σ = 1.048, 1.071 µm).
    - ``episode_length``: steps per episode (default 50).
    - ``action_scale_rad``: correction at |action| = 1 (default 2e-3 rad).
    - ``base_compensator``: None / ``"none"`` (nominal inverse kinematics), a path of a saved
      compensator (``fourrrr.compensation.base.load``), or an object with ``command(poses)``.
    - ``workspace_half_width_mm``: target square half-width, ≤ 80 (default 60 mm).
    - ``phi_half_range_deg``: target orientation range, ≤ 10 (default 0°).
    - ``reward_scale_mm``: see Rewards (default 0.1 mm).
    - ``preload_penalty``: see Rewards (default 0).
    - ``reward_shape``: ``"linear"`` (default), ``"squared"`` or ``"quadratic"``, see Rewards.
    - ``cell``: a :class:`fourrrr.measure.cell.RobotCell` to use instead of the simulator (then
      ``preset``/``backend``/``randomize``/``geometry``/``nongeometric``/``tracker_noise``
      do not apply).
    - ``render_mode``: None, ``"rgb_array"`` (uint8 (H, W, 3): the mechanism from the true
      pose and true geometry, the pose error magnified ``render_error_gain`` times) or
      ``"human"`` (a matplotlib window; only where a display exists, else a RuntimeError
      at construction).
    - ``render_error_gain``: error magnification in the picture (default 1000).
    - ``render_size_px``: image side (default 400).

    Pickling (and ``copy.deepcopy``) rebuilds the robot and replays the current episode
    from its seed and actions, rather than pickling the pymunk world; the copy continues
    exactly as the original (after a failed step too: it replays the good steps, and a
    demanded reset is demanded of the copy as well).

    ## Version History

    * v0: initial version (``reward_shape`` with its ``"quadratic"`` value, ``reward_for``,
      ``reward_error`` and ``info["previous_target_pose"]`` added later; nothing an existing
      caller sees changed). Later in v0, a failed move: it used to raise the pymunk robot's
      bare ``SimulationError`` where ``WorkspaceError`` was documented, and the env went on
      from the broken world (true errors of tens of mm where a replay gave 0.2 mm; a pickled
      copy differed). Now both kinds are ``fourrrr.robots.analytic.MoveError`` and the env is restored
      or demands a reset (Episode End); the steps of a run without failures are unchanged,
      bit for bit.
    """

    # The class lists every mode it supports (so gymnasium.make hands "human" to the constructor,
    # which says clearly when there is no display); an instance lists the modes it can render
    # in this process (no "human" without a display), which is what the env checkers try.
    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 10}

    def __init__(self, preset: str = "paper", backend: str = "pymunk", randomize: str = "none",
                 geometry: Geometry | None = None, nongeometric: bool = True, tracker_noise: bool = True,
                 episode_length: int = EPISODE_LENGTH, action_scale_rad: float = ACTION_SCALE_RAD,
                 base_compensator: Compensator | str | os.PathLike | None = None,
                 workspace_half_width_mm: float = WORKSPACE_HALF_WIDTH_MM, phi_half_range_deg: float = 0.0,
                 reward_scale_mm: float = REWARD_SCALE_MM, preload_penalty: float = 0.0,
                 reward_shape: str = "linear", cell: RobotCell | None = None, render_mode: str | None = None,
                 render_error_gain: float = RENDER_ERROR_GAIN, render_size_px: int = RENDER_SIZE_PX):
        self._init_kwargs = dict(
            preset=preset, backend=backend, randomize=randomize, geometry=geometry, nongeometric=nongeometric,
            tracker_noise=tracker_noise, episode_length=episode_length, action_scale_rad=action_scale_rad,
            base_compensator=base_compensator, workspace_half_width_mm=workspace_half_width_mm,
            phi_half_range_deg=phi_half_range_deg, reward_scale_mm=reward_scale_mm, preload_penalty=preload_penalty,
            reward_shape=reward_shape, cell=cell, render_mode=render_mode, render_error_gain=render_error_gain, render_size_px=render_size_px)
        if preset not in PRESETS:
            raise InputError(f"preset must be one of {', '.join(PRESETS)}, got {preset!r}")
        if backend not in BACKENDS:
            raise InputError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
        if reward_shape not in REWARD_SHAPES:
            raise InputError(f"reward_shape must be one of {', '.join(REWARD_SHAPES)}, got {reward_shape!r}")
        if randomize not in RANDOMIZE:
            raise InputError(f"randomize must be one of {', '.join(RANDOMIZE)}, got {randomize!r}")
        if randomize == "geometry" and preset == "nominal":
            raise InputError("randomize='geometry' needs a preset with tolerances; 'nominal' has none (use 'paper')")
        if randomize == "geometry" and geometry is not None:
            raise InputError("geometry fixes the robot, randomize='geometry' draws one per reset: pass one of them")
        if geometry is not None and not isinstance(geometry, Geometry):
            raise TypeError(f"geometry: expected a fourrrr.Geometry, got {type(geometry).__name__}")
        if cell is not None:
            if not isinstance(cell, RobotCell):
                raise TypeError(f"cell: expected a fourrrr.measure.cell.RobotCell (with move() and reset()), "
                                f"got {type(cell).__name__}")
            if randomize != "none" or geometry is not None:
                raise InputError("cell is a given robot: randomize and geometry do not apply to it")
        if isinstance(episode_length, bool) or int(episode_length) != episode_length or episode_length < 1:
            raise InputError(f"episode_length must be an integer >= 1, got {episode_length!r}")
        for name, v in (("action_scale_rad", action_scale_rad), ("reward_scale_mm", reward_scale_mm)):
            if not (np.isfinite(v) and v > 0):
                raise InputError(f"{name} must be finite and > 0, got {v!r}")
        if not (np.isfinite(workspace_half_width_mm) and 0 < workspace_half_width_mm <= MAX_WORKSPACE_HALF_WIDTH_MM):
            raise InputError(f"workspace_half_width_mm must be in (0, {MAX_WORKSPACE_HALF_WIDTH_MM:g}] mm, "
                             f"got {workspace_half_width_mm!r}")
        if not (np.isfinite(phi_half_range_deg) and 0 <= phi_half_range_deg <= MAX_PHI_HALF_RANGE_DEG):
            raise InputError(f"phi_half_range_deg must be in [0, {MAX_PHI_HALF_RANGE_DEG:g}]°, got {phi_half_range_deg!r}")
        for name, v in (("preload_penalty", preload_penalty), ("render_error_gain", render_error_gain)):
            if not (np.isfinite(v) and v >= 0):
                raise InputError(f"{name} must be finite and >= 0, got {v!r}")
        if render_mode is not None and render_mode not in ("rgb_array", "human"):
            raise InputError(f"render_mode must be None, 'rgb_array' or 'human', got {render_mode!r}")
        if render_mode == "human" and not display_available():
            raise RuntimeError("render_mode='human' needs a display (DISPLAY / WAYLAND_DISPLAY is not set); "
                               "use render_mode='rgb_array' and save or show the frames yourself")
        if int(render_size_px) != render_size_px or not 64 <= render_size_px <= 4096:
            raise InputError(f"render_size_px must be an integer in [64, 4096], got {render_size_px!r}")

        if not display_available():
            self.metadata = {**type(self).metadata, "render_modes": ["rgb_array"]}
        self.preset = preset
        self.backend = backend
        self.randomize = randomize
        self.nongeometric = bool(nongeometric)
        self.tracker_noise = bool(tracker_noise)
        self.episode_length = int(episode_length)
        self.action_scale_rad = float(action_scale_rad)
        self.workspace_half_width_mm = float(workspace_half_width_mm)
        self.phi_half_range_rad = math.radians(phi_half_range_deg)
        self.reward_scale_mm = float(reward_scale_mm)
        self.preload_penalty = float(preload_penalty)
        self.reward_shape = reward_shape
        self.render_mode = render_mode
        self.render_error_gain = float(render_error_gain)
        self.render_size_px = int(render_size_px)
        self.model_geometry = Geometry.nominal()  # the controller's model: base "none" and the null space n
        self.base_compensator = self._resolve_compensator(base_compensator)
        self._fixed_geometry = geometry
        self._own_cell = cell is None
        self.cell: RobotCell | None = cell
        if self._own_cell and randomize == "none":
            self.cell = self._build_cell(None)

        self.action_space = spaces.Box(-1.0, 1.0, shape=(N_CHAINS,), dtype=np.float32)
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(len(OBS_NAMES),), dtype=np.float32)

        self._targets: FloatArray | None = None  # (episode_length + 1, 3) [mm, mm, rad]
        self._base_cmds: FloatArray | None = None  # (episode_length + 1, 4) [rad]
        self._t = 0
        self._robot_seed = -1
        self._last: dict[str, Any] | None = None  # last move, for render
        self._episode_rng_state: dict | None = None
        self._actions: list[npt.NDArray[np.float32]] = []
        self._failure: str | None = None  # why step() demands a reset (Episode End); None: it does not
        self._figure = None

    # --- construction helpers ---------------------------------------------------------------
    def _resolve_compensator(self, base: Any) -> Compensator | None:
        if base is None or (isinstance(base, str) and base == "none"):
            return None
        if isinstance(base, (str, os.PathLike)):
            return load_compensator(Path(base))
        if not callable(getattr(base, "command", None)):
            raise TypeError(f"base_compensator: expected None, 'none', a compensator file or an object with "
                            f"command(poses), got {type(base).__name__}")
        return base

    def _build_cell(self, robot_seed: int | None) -> SimulatedCell:
        spec = robot_spec(self.preset, robot_seed)
        geometry = self._fixed_geometry if self._fixed_geometry is not None else spec.geometry
        ng = spec.nongeometric if self.nongeometric else NonGeometric.off()
        if self.backend == "pymunk":
            from fourrrr.robots.pymunk_robot import PymunkRobot

            robot = PymunkRobot(geometry, nongeometric=ng, seed=0, stiffness=spec.stiffness)
        else:
            robot = AnalyticRobot(geometry, ng, seed=0, stiffness=spec.stiffness)
        tracker = LaserTracker() if self.tracker_noise else LaserTracker.ideal()
        return SimulatedCell(robot, tracker)

    def base_commands(self, targets: npt.ArrayLike) -> FloatArray:
        """Base compensator's commands for targets (n, 3) [mm, mm, rad] -> (n, 4) [rad]."""
        t = np.atleast_2d(np.asarray(targets, dtype=np.float64))
        if self.base_compensator is None:
            out = inverse(self.model_geometry, t)
        else:
            out = np.asarray(self.base_compensator.command(t), dtype=np.float64).reshape(t.shape[0], N_CHAINS)
        if not np.all(np.isfinite(out)):
            raise InputError("base compensator returned a non-finite command")
        return out

    # --- Gymnasium API ----------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._episode_rng_state = self.np_random.bit_generator.state
        self._actions = []
        self._failure = None
        try:
            info = self._start_episode()
        except BaseException as exc:  # no episode to step in (nor for a copy to replay)
            self._targets, self._episode_rng_state = None, None
            self._failure = f"reset() failed ({type(exc).__name__}: {exc})"
            raise
        if self.render_mode == "human":
            self.render()
        return self._observation(), info

    def _start_episode(self) -> dict[str, Any]:
        rng = self.np_random
        if self.randomize == "geometry":
            self._robot_seed = int(rng.integers(0, 2 ** 31 - 1))
            self.cell = self._build_cell(self._robot_seed)
        else:
            self._robot_seed = -1
        cell_seed = int(rng.integers(0, 2 ** 63 - 1))
        n = self.episode_length + 1
        hw = self.workspace_half_width_mm
        xy = rng.uniform(-hw, hw, size=(n, 2))
        phi = rng.uniform(-self.phi_half_range_rad, self.phi_half_range_rad, size=(n, 1))
        self._targets = np.hstack([xy, phi])
        self._base_cmds = self.base_commands(self._targets)
        self._home_cmd = self.base_commands(HOME_POSE)[0]
        self._t = 0
        assert self.cell is not None
        self.cell.reset(cell_seed)
        info = self._move(HOME_POSE, self._home_cmd, np.zeros(N_CHAINS))
        if self.preload_penalty > 0 and not np.all(np.isfinite(info["servo_torques_Nm"])):
            raise InputError(f"preload_penalty = {self.preload_penalty:g} needs servo torques, and the cell "
                             f"{type(self.cell).__name__} does not report servo_torques_Nm")
        return info

    def _check_action(self, action: Any) -> npt.NDArray[np.float64]:
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InputError(f"action: expected 4 numbers (shape (4,)), got {action!r} ({exc})") from None
        if a.shape != (N_CHAINS,):
            raise InputError(f"action: expected shape ({N_CHAINS},), got shape {a.shape}")
        for i in range(N_CHAINS):
            if not math.isfinite(a[i]):
                raise InputError(f"action[{i}] (correction of servo {i + 1}) is {a[i]}, must be finite")
        return np.clip(a, -1.0, 1.0)

    def step(self, action: Any):
        a = self._check_action(action)
        if self._failure is not None:
            raise gym.error.ResetNeeded(f"{self._failure}; call reset()")
        if self._targets is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        if self._t >= self.episode_length:
            raise gym.error.ResetNeeded(f"the episode is over ({self.episode_length} steps, truncated); call reset()")
        reward, info = self._step_checked(a)
        self._actions.append(np.array(action, dtype=np.float64))
        if self.render_mode == "human":
            self.render()
        truncated = self._t >= self.episode_length
        return self._observation(), reward, False, truncated, info

    def _step_checked(self, a: npt.NDArray[np.float64]) -> tuple[float, dict[str, Any]]:
        t = self._t
        correction = self.action_scale_rad * a
        info = self._move(self._targets[t], self._base_cmds[t], correction)  # may raise: then t is unchanged
        self._t = t + 1
        info["step"] = self._t
        reward = self.reward_for(info["measured_pose"], info["target_pose"], info)
        return float(reward), info

    def reward_for(self, measured_pose: npt.ArrayLike, target_pose: npt.ArrayLike,
                       info: dict[str, Any] | None = None) -> npt.NDArray[np.float64]:
        """The reward of Rewards for a measured pose ``measured_pose`` and a target ``target_pose``,
        both (..., 3) [mm, mm, rad]; shape (...). ``info``: the step's info (its
        ``preload_torque_Nm`` for ``preload_penalty``; needed only when that is > 0).

        The one formula: ``step`` uses it, and so can a learner that asks what a past command
        would have scored for another target (hindsight relabelling: the robot's response to a
        command does not depend on the target it was meant for).
        """
        # (not named compute_reward: SB3's checker would take the env for a goal-conditioned one)
        e = self.reward_error(measured_pose, target_pose)
        if self.reward_shape == "quadratic":
            reward = -np.sum(e * e, axis=-1)
        else:
            reward = -(np.hypot(e[..., 0], e[..., 1]) + np.abs(e[..., 2]))
            if self.reward_shape == "squared":
                reward = -reward * reward
        if self.preload_penalty > 0:
            if info is None:
                raise InputError("reward_for: info (with preload_torque_Nm) is needed when preload_penalty > 0")
            reward = reward - self.preload_penalty * abs(info["preload_torque_Nm"])
        return np.asarray(reward, dtype=np.float64)

    def reward_error(self, measured_pose: npt.ArrayLike, target_pose: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """The pose error the reward is a norm of: ``(δx, δy, 112 mm/rad · δφ) / reward_scale_mm``,
        shape (..., 3) [-], δ = measured - target (φ wrapped), both (..., 3) [mm, mm, rad].

        ``reward_for`` is ``-(|e_xy| + |e_φ|)`` ("linear"), its square ("squared") or ``-|e|²``
        ("quadratic") of this, less the preload penalty; a learner may regress it as the
        achieved goal the reward is computed from."""
        err = _pose_error(np.asarray(measured_pose, dtype=np.float64), np.asarray(target_pose, dtype=np.float64))
        return err * np.array([1.0, 1.0, ORIENTATION_WEIGHT_MM_PER_RAD]) / self.reward_scale_mm

    def _move(self, target: FloatArray, base_cmd: FloatArray, correction: FloatArray) -> dict[str, Any]:
        """Move the cell to ``base_cmd + correction`` (4,) [rad] for ``target`` (3,); the step's info.

        Nothing of the env changes before the cell has moved, so a cell that restores a failed
        move leaves the env as it was; any other failure demands a reset (Episode End).
        """
        cmd = base_cmd + correction
        try:
            m1, m2 = self.cell.move(cmd)
        except BaseException as exc:
            if not restores_failed_move(self.cell):
                self._failure = (f"the last move failed ({type(exc).__name__}: {exc}) and the cell "
                                 f"{type(self.cell).__name__} does not say it restores a failed move")
            raise
        try:
            return self._moved(target, base_cmd, correction, cmd, m1, m2)
        except BaseException as exc:  # the robot has moved: the env cannot take the step back
            self._failure = f"the cell's result of the last move was refused ({type(exc).__name__}: {exc})"
            raise

    def _moved(self, target: FloatArray, base_cmd: FloatArray, correction: FloatArray, cmd: FloatArray,
               m1: Any, m2: Any) -> dict[str, Any]:
        """The info of a move to ``cmd`` (4,) [rad] measured at ``m1``, ``m2`` (2,) [mm]; keeps it for render."""
        m1 = np.array(m1, dtype=np.float64).reshape(2)
        m2 = np.array(m2, dtype=np.float64).reshape(2)
        measured = pose_from_points(m1, m2)
        err = _pose_error(measured, target)
        true_pose = optional_attribute(self.cell, "true_pose", (3,))
        true_err = np.full(3, np.nan) if true_pose is None else _pose_error(true_pose, target)
        torques = optional_attribute(self.cell, "servo_torques_Nm", (N_CHAINS,))
        if torques is None:
            torques, preload = np.full(N_CHAINS, np.nan), math.nan
        else:
            preload = float(internal_force_direction(self.model_geometry, measured) @ torques)
        info = {
            "step": self._t,
            "target_pose": np.array(target, dtype=np.float64),
            "previous_target_pose": np.array(HOME_POSE if self._t == 0 else self._targets[self._t - 1], dtype=np.float64),
            "base_cmd_rad": np.array(base_cmd, dtype=np.float64),
            "correction_rad": np.array(correction, dtype=np.float64),
            "alpha_cmd_rad": cmd,
            "m1_mm": m1,
            "m2_mm": m2,
            "measured_pose": measured.copy(),
            "measured_error_x_mm": float(err[0]),
            "measured_error_y_mm": float(err[1]),
            "measured_error_mm": float(math.hypot(err[0], err[1])),
            "measured_error_phi_deg": float(math.degrees(err[2])),
            "weighted_error_mm": float(math.hypot(err[0], err[1]) + ORIENTATION_WEIGHT_MM_PER_RAD * abs(err[2])),
            "true_pose": np.full(3, np.nan) if true_pose is None else true_pose.copy(),
            "true_error_x_mm": float(true_err[0]),
            "true_error_y_mm": float(true_err[1]),
            "true_error_mm": float(math.hypot(true_err[0], true_err[1])),
            "true_error_phi_deg": float(math.degrees(true_err[2])),
            "servo_torques_Nm": torques,
            "preload_torque_Nm": preload,
            "robot_seed": self._robot_seed,
        }
        self._last = {"target": np.array(target, dtype=np.float64), "measured": measured.copy(),
                      "true_pose": None if true_pose is None else true_pose.copy(), "info": dict(info)}
        return info

    def _observation(self) -> npt.NDArray[np.float32]:
        t = self._t
        prev = HOME_POSE if t == 0 else self._targets[t - 1]
        return normalise_observation(self._targets[t], prev, self._base_cmds[t])

    # --- rendering --------------------------------------------------------------------------
    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array' or 'human'")
            return None
        frame = self._frame()
        if self.render_mode == "rgb_array":
            return frame
        self._show(frame)
        return None

    def _frame(self) -> npt.NDArray[np.uint8]:
        from fourrrr_env.render import draw_robot

        if self._last is None:
            raise gym.error.ResetNeeded("call reset() before render()")
        geometry = getattr(self.cell, "geometry", None)
        if not isinstance(geometry, Geometry):
            geometry = self.model_geometry
        last = self._last
        pose = last["true_pose"] if last["true_pose"] is not None else last["measured"]
        info = last["info"]
        err_mm = info["true_error_mm"] if last["true_pose"] is not None else info["measured_error_mm"]
        err_phi = info["true_error_phi_deg"] if last["true_pose"] is not None else info["measured_error_phi_deg"]
        caption = (f"step {self._t}/{self.episode_length}  err {1e3 * err_mm:.1f} um, {err_phi:+.4f} deg  "
                   f"(arrows x{self.render_error_gain:g})")
        return draw_robot(geometry, pose, last["target"], size=self.render_size_px, gain=self.render_error_gain,
                          workspace_half_width_mm=self.workspace_half_width_mm, caption=caption)

    def _show(self, frame: npt.NDArray[np.uint8]) -> None:
        import matplotlib.pyplot as plt

        if self._figure is None:
            plt.ion()
            fig, ax = plt.subplots(figsize=(6, 6))
            ax.set_axis_off()
            self._figure = (fig, ax.imshow(frame))
            if fig.canvas.manager is not None:
                fig.canvas.manager.set_window_title("FourRRR-v0")
        else:
            self._figure[1].set_data(frame)
        self._figure[0].canvas.draw_idle()
        plt.pause(1.0 / self.metadata["render_fps"])

    def close(self) -> None:
        if self._figure is not None:
            import matplotlib.pyplot as plt

            plt.close(self._figure[0])
            self._figure = None

    # --- pickling: rebuild the robot, replay the episode ------------------------------------
    def __getstate__(self) -> dict[str, Any]:
        kwargs = dict(self._init_kwargs)
        kwargs["base_compensator"] = self.base_compensator  # the loaded object: the copy needs no file
        if self._own_cell:
            kwargs["cell"] = None
        else:
            kwargs["cell"] = self.cell
        return {
            "kwargs": kwargs,
            "np_random_seed": self._np_random_seed,
            "np_random_state": None if self._np_random is None else self._np_random.bit_generator.state,
            "episode_rng_state": self._episode_rng_state,
            "actions": [a.copy() for a in self._actions],
            "failure": self._failure,
            "action_space": self.action_space,
            "spec": self.spec,
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(**state["kwargs"])
        self.action_space = state["action_space"]
        self.spec = state["spec"]
        if state["episode_rng_state"] is None:  # before the first reset, or after a failed one
            if state.get("np_random_state") is not None:  # (.get: a pickle from before these keys)
                rng = np.random.Generator(np.random.PCG64())
                rng.bit_generator.state = state["np_random_state"]
                self._np_random, self._np_random_seed = rng, state["np_random_seed"]
            self._failure = state.get("failure")
            return
        rng = np.random.Generator(np.random.PCG64())
        rng.bit_generator.state = state["episode_rng_state"]
        self._np_random, self._np_random_seed = rng, state["np_random_seed"]
        self._episode_rng_state = rng.bit_generator.state
        self._start_episode()
        for a in state["actions"]:  # the good steps only: a failed one left nothing to replay
            self._step_checked(self._check_action(a))
            self._actions.append(a)
        self._failure = state.get("failure")


def _pose_error(pose: FloatArray, target: FloatArray) -> FloatArray:
    """pose - target (..., 3) [mm, mm, rad], phi wrapped to (-pi, pi]."""
    e = np.asarray(pose, dtype=np.float64) - np.asarray(target, dtype=np.float64)
    e[..., 2] = (e[..., 2] + math.pi) % (2 * math.pi) - math.pi
    return e
