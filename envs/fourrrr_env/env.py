"""``FourRRR-v0``: learn a joint-space correction on top of a base compensator of the paper's 4RRR.

See :class:`FourRRREnv`: :class:`fourrrr_env.planar.PlanarRRREnv` (``PlanarRRR-v0``, any planar
n-RRR) on the paper's robot. The robot behind the env is any :class:`fourrrr.measure.cell.RobotCell`
(default: the pymunk simulator measured by a simulated laser tracker), so the same env
runs on a real robot's driver.
"""

from __future__ import annotations

from typing import Any

from fourrrr_env import ENV_ID
from fourrrr_env.planar import PlanarRRREnv

__all__ = ["FourRRREnv", "PlanarRRREnv"]


class FourRRREnv(PlanarRRREnv):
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

    With ``observe_error=True`` (``FourRRR-Drift-v0``) the box is (13,): slots 10, 11, 12 are the last
    move's measured δx, δy and r·δφ (r = 112 mm/rad) over 0.1 mm, clipped to [-1, 1]; the home move's
    at the first step.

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
    env = gym.make("FourRRR-v0", preset="paper-no-backlash", backend="pymunk", episode_length=50)
    ```

    - ``preset``: ``"paper-no-backlash"`` (default; the embedded robot with every non-geometric error
      but a reducer dead band), ``"paper"`` (the same robot with its reducers' dead band, 0.005-0.01°
      per servo: the library's default robot, registered as ``FourRRR-Backlash-v0``) or
      ``"nominal"`` (error-free).
    - ``backend``: ``"pymunk"`` (default; rigid-body simulation) or ``"analytic"``
      (compliant equilibrium, ``fourrrr.robots.analytic.AnalyticRobot``).
    - ``randomize``: ``"none"`` (default; the preset's robot) or ``"geometry"`` (domain
      randomisation: a fresh robot per reset from the preset's tolerances; not for "nominal").
    - ``geometry``: a fixed true :class:`fourrrr.Geometry` instead of the preset's.
    - ``nongeometric``: False switches every non-geometric error off (default True).
    - ``tracker_noise``: False gives an ideal tracker (default True: σ = 1.048, 1.071 µm).
    - ``instrument``: read the robot with a lab's instrument instead (SPEC §12: an instrument file, a
      shipped name such as ``"tracker-1smr"`` or ``"camera-3marker"``, or a ``fourrrr`` ``Instrument``;
      default None, the paper's tracker), standing in a setup drawn by ``instrument_setup_seed``
      (default 0: 1.5-3 m away at any angle, its points 1-3 mm off their mounts). The observation keeps
      the base-frame targets; the reward and ``info["target_pose"]``, ``["measured_pose"]``,
      ``["true_pose"]`` and the errors are the tool point (the instrument's point 1) and the
      orientation in the instrument's frame, as it reads them; a one-point instrument reads no
      orientation (its phi error is 0). A ``base_compensator`` calibrated with the instrument is given
      the targets in its frame.
    - ``episode_length``: steps per episode (default 50).
    - ``action_scale_rad``: correction at |action| = 1 (default 2e-3 rad).
    - ``base_compensator``: None / ``"none"`` (nominal inverse kinematics), a path of a saved
      compensator (read by ``fourrrr.compensation.load_compensator``), or an object with ``command(poses)``.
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
    - ``drift``: ``"none"`` (default) or ``"thermal"``: the robot changes while it works (the hall's
      air wanders about the calibration temperature, σ 1.5 K over hours; the structure follows with a
      30 min lag; the aluminium base plate grows away from its dowel at chain 1, the steel links and
      platform grow too: about 9 µm at the platform per kelvin; 10 s per move:
      ``fourrrr.robots.thermal``). The thermal state outlives episodes: a seeded ``reset`` starts a new
      history (the robot at the air's temperature, drawn), an unseeded one goes on. ``info`` then also
      has ``thermal_shift_x_mm``, ``thermal_shift_y_mm``: what the expansion did to the move (an
      oracle's knowledge, for floors; not observed).
    - ``observe_error``: True appends 3 slots to the observation, the last move's measured error
      (δx, δy, r·δφ) / 0.1 mm, clipped to [-1, 1] (the home move's at the first step): what the
      instrument read last, which a policy needs to follow a drifting robot (default False).

    Pickling (and ``copy.deepcopy``) rebuilds the robot and replays the current episode
    from its seed and actions, rather than pickling the pymunk world; the copy continues
    exactly as the original (after a failed step too: it replays the good steps, and a
    demanded reset is demanded of the copy as well).

    ## Version History

    * v0: initial version. Added within v0, with every observation, reward and info entry of a
      seeded episode unchanged: the ``reward_shape`` option (with ``"quadratic"``), the
      ``reward_for`` and ``reward_error`` methods and ``info["previous_target_pose"]``. Changed
      within v0: a move the robot cannot make raises ``fourrrr.robots.analytic.MoveError`` (it
      raised pymunk's ``SimulationError`` and went on from a broken world), and the env is
      restored or demands a reset (Episode End); ``FourRRR-v0`` is ``PlanarRRR-v0`` on the paper's
      robot, whose ``robot=`` argument takes any other. Added within v0: ``instrument`` and
      ``instrument_setup_seed`` (issue 25); without them every seeded episode is unchanged. Also
      within v0: ``reset(options=...)`` with any option is refused (none was ever read: an option
      there was silently ignored), a complex action is refused (its imaginary part was dropped), and
      ``episode_length=nan`` is the option's one-line error. Added within v0: a vector entry point
      (issue 26), ``gym.make_vec("FourRRR-v0", num_envs=N)`` steps N robots as one batch
      (:class:`fourrrr_env.vector.FourRRRVectorEnv`); ``gym.make``'s env is unchanged. Added within
      v0: ``drift`` and ``observe_error`` (issue 26, the task ``FourRRR-Drift-v0``); without them every
      seeded episode is unchanged. Changed within v0 (issue 27): a ``base_compensator`` whose model
      has the backlash term (a structured model trained on a robot with a dead band) commands an
      episode's targets in order, each from the one before (the first from the home move); every
      other base, the shipped ones included, commands as before. Renamed within v0 (issue 27): the
      ``"paper"`` preset now has its reducers' dead band and is the library's default robot; the
      robot without it, this env's default and the robot of every seeded episode before, is
      ``preset="paper-no-backlash"``, so ``gym.make("FourRRR-v0")`` is unchanged bit for bit; the
      former ``"backlash"`` preset is ``"paper"`` (``FourRRR-Backlash-v0``, unchanged too). An
      explicit ``preset="paper"`` now gets the dead band.
    """

    env_id = ENV_ID
    takes_robot = False  # always the paper's robot

    def __init__(self, **options: Any):
        super().__init__(robot=None, **options)
        self._init_kwargs = options  # what a pickled copy is rebuilt from: the paper's robot is implied
