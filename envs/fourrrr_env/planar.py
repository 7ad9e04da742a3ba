"""``PlanarRRR-v0``: learn a joint-space correction on top of a base compensator of any planar n-RRR.

See :class:`PlanarRRREnv`. ``FourRRR-v0`` (:class:`fourrrr_env.env.FourRRREnv`) is this env on the
paper's 4RRR. The robot behind the env is any :class:`fourrrr.measure.cell.RobotCell` (default: the
pymunk simulator of the robot, measured by a simulated laser tracker), so the same env runs on a
real robot's driver.
"""

from __future__ import annotations

import math
import os
from dataclasses import fields, replace
from typing import Any

import gymnasium as gym
import numpy as np
import numpy.typing as npt
from gymnasium import spaces

from fourrrr.errors import InputError
from fourrrr.measure import RobotCell
from fourrrr.model import Geometry, inverse
from fourrrr.model.description import RobotDescription, load_robot
from fourrrr.rl.spaces import FEEDBACK_SLOTS, HOME_POSE, reward_of_error, spaces_of
from fourrrr_env import PLANAR_ENV_ID
from fourrrr_env.drift import DriftOptions
from fourrrr_env.instrument import instrument_view
from fourrrr_env.moves import MeasuredMoves
from fourrrr_env.options import (
    EnvOptions,
    build_cell,
    check_options,
    display_available,
    parse_action,
    resolve_compensator,
)
from fourrrr_env.render import Rendering
from fourrrr_env.replay import ReplayPickling

FloatArray = npt.NDArray[np.float64]


class PlanarRRREnv(Rendering, ReplayPickling, DriftOptions, MeasuredMoves, gym.Env):
    """
    ## Description

    A planar n-RRR parallel positioner (n >= 3 chains, each a servo-driven link O_n B_n and a
    follower B_n C_n to the platform; n = 3 non-redundant, n >= 4 redundantly actuated),
    described by a robot file (SPEC §11). Its geometric errors (7n parameters), reducer
    transmission errors, joint clearance and servo noise put the platform away from where the
    nominal model says.

    Each episode is a seeded sequence of target poses, uniform in the square
    ``|x|, |y| <= workspace_half_width_mm`` (orientation uniform in ``±phi_half_range_deg``, 0
    by default). At each step a **base compensator** (nominal inverse kinematics, a saved
    compensator file of this robot, or a compensator object) gives the joint command for the
    current target; the agent adds a bounded joint-space correction; the robot moves there and
    settles (pymunk rigid-body simulation by default), and a laser tracker measures two points
    on the platform, from which the pose follows (SPEC §6). The agent learns the residual the
    base leaves, which depends on the target and, through clearance, on the direction the robot
    came from. ``FourRRR-v0`` is this env on the paper's 4RRR.

    ## Action Space

    ``Box(-1, 1, (n,), float32)``: the joint correction, in units of ``action_scale_rad`` (default
    2e-3 rad); ``alpha_cmd = base_cmd + action_scale_rad * action``. Values outside [-1, 1] are
    clipped; a wrongly shaped or non-finite action raises ``ValueError`` naming the index and
    leaves the env untouched.

    | Num           | Action                                  | Min | Max | Unit                     |
    |---------------|-----------------------------------------|-----|-----|--------------------------|
    | i (0 ≤ i < n) | correction of servo i + 1 (alpha_{i+1}) | -1  | 1   | ``action_scale_rad`` rad |

    For n >= 4 the n - 3 directions of the null space of Jᵀ change only the internal force
    (preload), ``info["preload_torque_Nm"]``.

    ## Observation Space

    ``Box(-1, 1, (6 + n,), float32)``, fixed normalisations from the robot's description (not the
    options), each slot clipped to [-1, 1]; W = the robot's ``[workspace] half_width_mm`` (80 mm by
    default), Φ = its ``phi_half_range_deg`` (10°), α_home,i its nominal home angles:

    | Num       | Observation                         | Min | Max | Unit / normalisation             |
    |-----------|-------------------------------------|-----|-----|----------------------------------|
    | 0, 1      | target x, y                         | -1  | 1   | x_mm / W, y_mm / W               |
    | 2         | target phi                          | -1  | 1   | phi_rad / radians(Φ)             |
    | 3, 4      | previous target x, y (where it is)  | -1  | 1   | x_mm / W, y_mm / W               |
    | 5         | previous target phi                 | -1  | 1   | phi_rad / radians(Φ)             |
    | 6 + i     | base command of servo i + 1, i < n  | -1  | 1   | (alpha_i - α_home,i) / 0.6 rad   |

    The previous target of the first step is home (0, 0, 0).

    ## Rewards

    ``reward = -(|δxy|_mm + r · |δφ|_rad) / reward_scale_mm - preload_penalty · |τ_int|_Nm``, δ =
    measured pose - target, r the robot's mean platform radius [mm/rad] (an orientation error
    counts as the arc it moves the platform joints). ``reward_shape`` "squared" squares the error
    term, "quadratic" is ``-(δx² + δy² + (r δφ)²) / reward_scale_mm²``. ``τ_int``: the servo torque
    in the null space of Jᵀ (n = 4: signed along its unit vector; n > 4: the norm; 0 for n = 3).
    ``reward_for(measured, target, info)`` is this formula, vectorised; ``reward_error`` the
    error vector ``(δx, δy, r δφ) / reward_scale_mm`` it is a norm of.

    ## Starting State

    On reset the cell is reset (robot assembled at home, noise streams seeded from
    ``np_random``) and moved to the base command of home (0, 0, 0); with ``randomize="geometry"``
    a new robot of the preset's kind is drawn first (``robot_spec(preset, robot_seed, robot=...)``).
    The episode's ``episode_length + 1`` targets are drawn then.

    ## Episode End

    No termination; truncation after ``episode_length`` steps (default 50); a further ``step``
    raises ``gymnasium.error.ResetNeeded``. A failed move raises ``fourrrr.robots.analytic.MoveError``
    and leaves the env as before that ``step`` (a cell that restores a failed move), else every
    later ``step`` demands a reset (as ``FourRRR-v0``'s Episode End details).

    ## Info

    As ``FourRRR-v0``'s, with ``base_cmd_rad``, ``correction_rad``, ``alpha_cmd_rad`` and
    ``servo_torques_Nm`` of shape (n,) and ``weighted_error_mm`` = |δxy| + r |δφ|.

    ## Arguments

    ```python
    import fourrrr, gymnasium as gym
    env = gym.make("PlanarRRR-v0", robot="3rrr-120")       # or robot="my_robot.toml", or a RobotDescription
    ```

    - ``robot``: a robot description file (SPEC §11), a shipped name (``"paper-4rrr"``,
      ``"3rrr-120"``, ``"4rrr-asym"``) or a :class:`fourrrr.model.description.RobotDescription`
      (default None: the paper's robot).
    - ``workspace_half_width_mm``: target square half width, at most W (default None: the robot's
      ``calibration_half_width_mm``, 60 mm for the shipped robots); ``phi_half_range_deg`` at most Φ.
    - ``base_compensator``: None / ``"none"`` (the robot's nominal inverse kinematics), a saved
      compensator file or object; a model of another robot is refused with one line.
    - ``geometry``, ``cell``: a true geometry or a cell of this robot (another robot's is refused).
    - ``instrument``, ``instrument_setup_seed``: a lab's instrument in a drawn setup (as ``FourRRR-v0``).
    - ``preset``, ``backend``, ``randomize``, ``nongeometric``, ``tracker_noise``,
      ``episode_length``, ``action_scale_rad``, ``reward_scale_mm``, ``preload_penalty``,
      ``reward_shape``, ``render_mode``, ``render_error_gain``, ``render_size_px``, ``drift``,
      ``observe_error`` (3 more observation slots, 9 + n in all): as for
      ``FourRRR-v0`` (default ``"paper-no-backlash"``; for another robot the "paper" and
      "paper-no-backlash" presets draw its 7n errors with the paper's tolerances, "paper" a dead band
      per servo too).

    ## Version History

    * v0: initial version, the general form of ``FourRRR-v0`` (issue 14); with the paper's robot
      its observations, rewards and infos are those of ``FourRRR-v0``, bit for bit. Added within v0:
      the vector entry point ``gym.make_vec("PlanarRRR-v0", num_envs=N, robot=...)``
      (:class:`fourrrr_env.vector.PlanarRRRVectorEnv`, issue 26), and ``drift`` and ``observe_error``
      (issue 26); without them every seeded episode is unchanged. Changed within v0 (issue 27): a
      ``base_compensator`` with the backlash term commands an episode's targets in order, each from
      the one before (the first from the home move); every other base commands as before. Renamed
      within v0 (issue 27): the default preset is ``"paper-no-backlash"``, the former ``"paper"``
      (every seeded episode unchanged); ``"paper"`` now draws a reducer dead band per servo too.
    """

    # The class lists every mode it supports (so gymnasium.make hands "human" to the constructor,
    # which says clearly when there is no display); an instance lists the modes it can render
    # in this process (no "human" without a display), which is what the env checkers try.
    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 10}

    env_id = PLANAR_ENV_ID  # its name in a refusal of an unknown option
    takes_robot = True  # ``robot=`` is one of its options

    def __init__(self, robot: RobotDescription | str | os.PathLike | None = None, **options: Any):
        opts = EnvOptions.of(options, self.env_id, takes_robot=self.takes_robot)
        self._init_kwargs: dict[str, Any] = {"robot": robot, **options}  # what a pickled copy is rebuilt from
        self.robot = load_robot(None if robot is None else robot if isinstance(robot, RobotDescription) else str(robot))
        self.spaces = spaces_of(self.robot)
        half_width_mm = opts.workspace_half_width_mm
        if half_width_mm is None:  # the robot's calibration square
            half_width_mm = self.spaces.workspace_half_width_mm
            opts = replace(opts, workspace_half_width_mm=half_width_mm)
        check_options(self.spaces, **{f.name: getattr(opts, f.name) for f in fields(opts)})

        if not display_available():
            self.metadata = {**type(self).metadata, "render_modes": ["rgb_array"]}
        self.n_chains = self.robot.n_chains
        self.preset = opts.preset
        self.backend = opts.backend
        self.randomize = opts.randomize
        self.nongeometric = bool(opts.nongeometric)
        self.tracker_noise = bool(opts.tracker_noise)
        self.episode_length = int(opts.episode_length)
        self.action_scale_rad = float(opts.action_scale_rad)
        self.workspace_half_width_mm = float(half_width_mm)
        self.phi_half_range_rad = math.radians(opts.phi_half_range_deg)
        self.reward_scale_mm = float(opts.reward_scale_mm)
        self.preload_penalty = float(opts.preload_penalty)
        self.reward_shape = opts.reward_shape
        self.render_mode = opts.render_mode
        self.render_error_gain = float(opts.render_error_gain)
        self.render_size_px = int(opts.render_size_px)
        self.model_geometry = Geometry.nominal(self.robot)  # the controller's model: base "none" and the null space
        self.base_compensator = resolve_compensator(opts.base_compensator, self.robot)
        self.instrument_view = instrument_view(opts.instrument, opts.instrument_setup_seed)
        if self.instrument_view is not None and opts.cell is not None:
            raise InputError("cell is a given robot with its own instrument: instrument= does not apply to it")
        self._fixed_geometry = opts.geometry
        self._init_drift(opts.drift, opts.observe_error)
        self._own_cell = opts.cell is None
        self.cell: RobotCell | None = opts.cell
        if self._own_cell and opts.randomize == "none":
            self.cell = self._build_cell(None)

        self.action_space = spaces.Box(-1.0, 1.0, shape=(self.n_chains,), dtype=np.float32)
        obs_size = self.spaces.obs_size + (FEEDBACK_SLOTS if self.observe_error else 0)
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(obs_size,), dtype=np.float32)

        self._targets: FloatArray | None = None  # (episode_length + 1, 3) [mm, mm, rad]
        self._base_cmds: FloatArray | None = None  # (episode_length + 1, n) [rad]
        self._t = 0
        self._robot_seed = -1
        self._last: dict[str, Any] | None = None  # last move, for render
        self._episode_rng_state: dict | None = None
        self._actions: list[npt.NDArray[np.float32]] = []
        self._failure: str | None = None  # why step() demands a reset (Episode End); None: it does not
        self._figure = None

    def _build_cell(self, robot_seed: int | None) -> RobotCell:
        return self._attach_drift(self._build_simulated_cell(robot_seed))

    def _build_simulated_cell(self, robot_seed: int | None) -> RobotCell:
        return build_cell(
            self.preset,
            self.backend,
            robot_seed=robot_seed,
            geometry=self._fixed_geometry,
            nongeometric=self.nongeometric,
            tracker_noise=self.tracker_noise,
            robot=self.robot,
            tracker=None if self.instrument_view is None else self.instrument_view.tracker(),
        )

    def base_commands(self, targets: npt.ArrayLike, first: npt.ArrayLike | None = None) -> FloatArray:
        """Base compensator's commands for targets (m, 3) [mm, mm, rad] -> (m, n) [rad]. ``first`` (n,)
        [rad]: the rows are an episode's, visited in order from that command (the home move's), and a
        base whose model depends on each joint's approach (a residual model with the backlash term)
        commands each from the row before."""
        t = np.atleast_2d(np.asarray(targets, dtype=np.float64))
        base: Any = self.base_compensator
        if base is None:
            out = inverse(self.model_geometry, t)
        else:
            view = self.instrument_view
            if first is not None and view is None and getattr(base, "direction_dependent", False):
                cmd = base.command(t, approach="previous", first=first)
            else:
                cmd = base.command(t) if view is None else view.commands_for(base, t)
            out = np.asarray(cmd, dtype=np.float64).reshape(t.shape[0], self.n_chains)
        if not np.all(np.isfinite(out)):
            raise InputError("base compensator returned a non-finite command")
        return out

    # --- Gymnasium API ----------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if options:  # none is read: an option here would be silently ignored (SB3 passes {})
            raise InputError(
                f"reset(options=...): {self.env_id} takes no reset options, got {', '.join(map(repr, options))}; "
                "the env's options (episode_length, preset, ...) are gym.make's"
            )
        super().reset(seed=seed)
        self._reseed_drift(seed is not None, self.np_random)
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
        self._draw_episode()
        info = self._move(HOME_POSE, self._home_cmd, np.zeros(self.n_chains))
        if self.preload_penalty > 0 and not np.all(np.isfinite(info["servo_torques_Nm"])):
            raise InputError(
                f"preload_penalty = {self.preload_penalty:g} needs servo torques, and the cell "
                f"{type(self.cell).__name__} does not report servo_torques_Nm"
            )
        return info

    def _draw_episode(self, commands: bool = True) -> None:
        """Everything of a reset before the home move: a new robot (``randomize``), the targets and
        (``commands``) their base commands, the cell reset; all drawn from ``np_random`` (the vector
        env's reset too, which may command the targets of many envs at once)."""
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
        if commands:
            self._home_cmd = self.base_commands(HOME_POSE)[0]
            self._base_cmds = self.base_commands(self._targets, first=self._home_cmd)
        self._t = 0
        assert self.cell is not None
        self.cell.reset(cell_seed)

    def _check_action(self, action: Any) -> npt.NDArray[np.float64]:
        return parse_action(action, self.n_chains)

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
        slots = self._error_slots() if self.observe_error else None  # what the action was chosen on
        info = self._move(self._targets[t], self._base_cmds[t], correction)  # may raise: then t is unchanged
        if slots is not None:  # a relabelled twin of this move observed the same reading
            info["error_slots"] = slots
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
        """The pose error the reward is a norm of: ``(δx, δy, r · δφ) / reward_scale_mm``, r the
        robot's orientation weight (112 mm/rad for the paper's), shape (..., 3) [-], δ = measured -
        target (φ wrapped), both (..., 3) [mm, mm, rad].

        ``reward_for`` is ``-(|e_xy| + |e_φ|)`` ("linear"), its square ("squared") or ``-|e|²``
        ("quadratic") of this, less the preload penalty; a learner may regress it as the
        achieved goal the reward is computed from."""
        return self.spaces.reward_error(measured_pose, target_pose, self.reward_scale_mm)

    def _observation(self) -> npt.NDArray[np.float32]:
        t = self._t
        prev = HOME_POSE if t == 0 else self._targets[t - 1]
        obs = self.spaces.normalise(self._targets[t], prev, self._base_cmds[t])
        return np.concatenate([obs, self._error_slots()]) if self.observe_error else obs
