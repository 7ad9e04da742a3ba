"""``FourRRR-v0``: learn a joint-space correction on top of a base compensator of the 4RRR.

See :class:`FourRRREnv`. The robot behind the env is any :class:`fourrrr.measure.cell.RobotCell`
(default: the pymunk simulator measured by a simulated laser tracker), so the same env
runs on a real robot's driver.
"""

from __future__ import annotations

import math
import os
from typing import Any

import gymnasium as gym
import numpy as np
import numpy.typing as npt
from gymnasium import spaces

from fourrrr.compensation import Compensator
from fourrrr.errors import InputError
from fourrrr.measure import RobotCell, optional_attribute, restores_failed_move
from fourrrr.model import Geometry, inverse
from fourrrr.model.geometry import N_CHAINS
from fourrrr.rl.spaces import (
    EPISODE_LENGTH,
    HOME_POSE,
    OBS_NAMES,
    WORKSPACE_HALF_WIDTH_MM,
    normalise_observation,
    reward_error,
    reward_of_error,
)
from fourrrr_env.info import step_info
from fourrrr_env.options import (
    DEFAULT_ACTION_SCALE_RAD,
    DEFAULT_REWARD_SCALE_MM,
    RENDER_ERROR_GAIN,
    RENDER_SIZE_PX,
    build_cell,
    check_options,
    display_available,
    parse_action,
    resolve_compensator,
)
from fourrrr_env.render import Rendering
from fourrrr_env.replay import ReplayPickling

FloatArray = npt.NDArray[np.float64]


class FourRRREnv(Rendering, ReplayPickling, gym.Env):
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
    :func:`fourrrr.model.nullspace.internal_force_direction`) changes only the internal force (preload) of the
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
      bit for bit. Later in v0, code moved, no behaviour change: the observation and reward
      definitions live in ``fourrrr.rl.spaces`` (shared with the policy compensator), the null
      vector in ``fourrrr.model.nullspace``, the option checks and cell building in
      ``fourrrr_env.options``; ``fourrrr`` registers the env by its entry-point string. Every
      observation, reward and info entry is the same, bit for bit.
    """

    # The class lists every mode it supports (so gymnasium.make hands "human" to the constructor,
    # which says clearly when there is no display); an instance lists the modes it can render
    # in this process (no "human" without a display), which is what the env checkers try.
    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 10}

    def __init__(
        self,
        preset: str = "paper",
        backend: str = "pymunk",
        randomize: str = "none",
        geometry: Geometry | None = None,
        nongeometric: bool = True,
        tracker_noise: bool = True,
        episode_length: int = EPISODE_LENGTH,
        action_scale_rad: float = DEFAULT_ACTION_SCALE_RAD,
        base_compensator: Compensator | str | os.PathLike | None = None,
        workspace_half_width_mm: float = WORKSPACE_HALF_WIDTH_MM,
        phi_half_range_deg: float = 0.0,
        reward_scale_mm: float = DEFAULT_REWARD_SCALE_MM,
        preload_penalty: float = 0.0,
        reward_shape: str = "linear",
        cell: RobotCell | None = None,
        render_mode: str | None = None,
        render_error_gain: float = RENDER_ERROR_GAIN,
        render_size_px: int = RENDER_SIZE_PX,
    ):
        self._init_kwargs = dict(
            preset=preset,
            backend=backend,
            randomize=randomize,
            geometry=geometry,
            nongeometric=nongeometric,
            tracker_noise=tracker_noise,
            episode_length=episode_length,
            action_scale_rad=action_scale_rad,
            base_compensator=base_compensator,
            workspace_half_width_mm=workspace_half_width_mm,
            phi_half_range_deg=phi_half_range_deg,
            reward_scale_mm=reward_scale_mm,
            preload_penalty=preload_penalty,
            reward_shape=reward_shape,
            cell=cell,
            render_mode=render_mode,
            render_error_gain=render_error_gain,
            render_size_px=render_size_px,
        )
        check_options(**self._init_kwargs)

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
        self.base_compensator = resolve_compensator(base_compensator)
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

    def _build_cell(self, robot_seed: int | None) -> RobotCell:
        return build_cell(
            self.preset,
            self.backend,
            robot_seed=robot_seed,
            geometry=self._fixed_geometry,
            nongeometric=self.nongeometric,
            tracker_noise=self.tracker_noise,
        )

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
            self._robot_seed = int(rng.integers(0, 2**31 - 1))
            self.cell = self._build_cell(self._robot_seed)
        else:
            self._robot_seed = -1
        cell_seed = int(rng.integers(0, 2**63 - 1))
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
            raise InputError(
                f"preload_penalty = {self.preload_penalty:g} needs servo torques, and the cell "
                f"{type(self.cell).__name__} does not report servo_torques_Nm"
            )
        return info

    def _check_action(self, action: Any) -> npt.NDArray[np.float64]:
        return parse_action(action)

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

    def reward_for(
        self, measured_pose: npt.ArrayLike, target_pose: npt.ArrayLike, info: dict[str, Any] | None = None
    ) -> npt.NDArray[np.float64]:
        """The reward of Rewards for a measured pose ``measured_pose`` and a target ``target_pose``,
        both (..., 3) [mm, mm, rad]; shape (...). ``info``: the step's info (its
        ``preload_torque_Nm`` for ``preload_penalty``; needed only when that is > 0).

        The one formula: ``step`` uses it, and so can a learner that asks what a past command
        would have scored for another target (hindsight relabelling: the robot's response to a
        command does not depend on the target it was meant for).
        """
        # (not named compute_reward: SB3's checker would take the env for a goal-conditioned one)
        reward = reward_of_error(self.reward_error(measured_pose, target_pose), self.reward_shape)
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
        return reward_error(measured_pose, target_pose, self.reward_scale_mm)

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
                self._failure = (
                    f"the last move failed ({type(exc).__name__}: {exc}) and the cell "
                    f"{type(self.cell).__name__} does not say it restores a failed move"
                )
            raise
        try:
            return self._moved(target, base_cmd, correction, cmd, m1, m2)
        except BaseException as exc:  # the robot has moved: the env cannot take the step back
            self._failure = f"the cell's result of the last move was refused ({type(exc).__name__}: {exc})"
            raise

    def _moved(
        self, target: FloatArray, base_cmd: FloatArray, correction: FloatArray, cmd: FloatArray, m1: Any, m2: Any
    ) -> dict[str, Any]:
        """The info of a move to ``cmd`` (4,) [rad] measured at ``m1``, ``m2`` (2,) [mm]; keeps it for render."""
        true_pose = optional_attribute(self.cell, "true_pose", (3,))
        info = step_info(
            step=self._t,
            target=target,
            previous=HOME_POSE if self._t == 0 else self._targets[self._t - 1],
            base_cmd=base_cmd,
            correction=correction,
            cmd=cmd,
            m1=m1,
            m2=m2,
            true_pose=true_pose,
            torques=optional_attribute(self.cell, "servo_torques_Nm", (N_CHAINS,)),
            model_geometry=self.model_geometry,
            robot_seed=self._robot_seed,
        )
        self._last = {
            "target": np.array(target, dtype=np.float64),
            "measured": info["measured_pose"].copy(),
            "true_pose": None if true_pose is None else true_pose.copy(),
            "info": dict(info),
        }
        return info

    def _observation(self) -> npt.NDArray[np.float32]:
        t = self._t
        prev = HOME_POSE if t == 0 else self._targets[t - 1]
        return normalise_observation(self._targets[t], prev, self._base_cmds[t])
