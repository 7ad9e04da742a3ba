"""Training settings of one policy (:class:`RLTrainConfig`) and the study's defaults."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated, Literal

from fourrrr.console import DECIMAL, MAX_TRAINING_SEED, Option, check_fields
from fourrrr.errors import InputError
from fourrrr.measure.instrument import DEFAULT_INSTRUMENT, Instrument, expect_instrument
from fourrrr.model.description import DEFAULT_ROBOT, RobotDescription, expect_robot
from fourrrr.rl.actor import MAX_LAYER_UNITS
from fourrrr.rl.spaces import EPISODE_LENGTH, spaces_of
from fourrrr.robots import NO_BACKLASH_PRESET

if TYPE_CHECKING:
    from fourrrr.measure.setup import InstrumentSetup

__all__ = [
    "ACTIVATIONS",
    "CRITICS",
    "DEFAULT_BASE",
    "DEFAULT_OUT",
    "ENV_ID",
    "PLANAR_ENV_ID",
    "POLICY_ACTION_SCALE_RAD",
    "POLICY_REWARD_SCALE_MM",
    "RLSettings",
    "RLTrainConfig",
]

from fourrrr.io.shipped import DEFAULT_RL_OUT as DEFAULT_OUT
from fourrrr.io.shipped import SHIPPED_RESIDUAL as DEFAULT_BASE

# Env options for training (the env's own defaults suit the paper's calibrated level, 30x worse).
# The base compensator leaves ~8 µm RMS on the paper robot, of which ~6 µm is a systematic bias per
# target. 3e-4 rad moves the pose ~34 µm per unit action: the bias needs actions of ~0.2, and the
# hindsight twins (targets ~15 µm about the target) keep actions inside [-1, 1] (95 % of them at 20k
# steps). The reward scale puts the typical reward near -1.
POLICY_ACTION_SCALE_RAD = 3e-4  # joint correction at |action| = 1 [rad]
MAX_ACTION_SCALE_RAD = 1e-2  # joint correction at |action| = 1 [rad]: ~1 mm at the platform, 30x today's
MAX_DOMAIN_HALF_WIDTH_MM = 1e4  # training square half width [mm]: 10 m, past any planar positioner
MAX_ENT_COEF = 1e3  # SAC's entropy weight: the reward is ~1, so past this the policy is noise [-]
MAX_TIMESTEPS = 10**9  # env steps (each a tracker measurement) a run may ask for: years of a real robot [-]
POLICY_REWARD_SCALE_MM = 0.01  # reward -1 per 10 µm of weighted measured error [mm]
CRITICS = ("error-model", "reward-fit", "mlp")
# the Gymnasium ids the policies train in (registered by fourrrr_env through fourrrr.register_env)
ENV_ID = "FourRRR-v0"  # the paper's 4RRR
PLANAR_ENV_ID = "PlanarRRR-v0"  # any planar n-RRR (robot=)
ACTIVATIONS = ("tanh", "relu")


@dataclass(frozen=True)
class RLSettings:
    """Training settings of one policy but its robot (``training/train_rl.py`` adds ``--robot`` and
    the study's own arguments; :class:`RLTrainConfig` adds the robot, resolved)."""

    algorithm: str = "SAC"
    """RL algorithm: a key of ``fourrrr.rl.ALGOS`` (SAC, TD3, PPO; TQC with sb3-contrib)"""
    total_timesteps: Annotated[int, Option(high=MAX_TIMESTEPS)] = 20_000
    """env steps per training seed; each is one tracker measurement (the training budget)"""
    seed: Annotated[int, Option(high=MAX_TRAINING_SEED)] = 0
    """SB3, env and evaluation seed of a single training run (the study sets it per seed)"""
    preset: str = NO_BACKLASH_PRESET
    """robot preset to train and test on, a name of robots.PRESETS (default: FourRRR-v0's robot, the
    paper's without its reducers' dead band; "paper": with it, FourRRR-Backlash-v0's); for another
    robot either draws its errors with the paper's tolerances"""
    robot_seed: int | None = None
    """train on robot N of the preset's kind (``robots.robot_spec(preset, N)``); None: its embedded robot"""
    backend: str = "pymunk"
    """simulator, a name of robots.BACKENDS: pymunk rigid-body simulation or the analytic compliant equilibrium"""
    action_scale_rad: Annotated[float, Option(low=1e-12, high=MAX_ACTION_SCALE_RAD)] = POLICY_ACTION_SCALE_RAD
    """joint correction at |action| = 1 [rad] (3e-4 rad moves the platform ~34 µm)"""
    reward_scale_mm: Annotated[float, Option(low=1e-9, high=1e3)] = POLICY_REWARD_SCALE_MM
    """error unit of the reward: reward = -h(weighted measured error / this), h the reward_shape's norm [mm]"""
    reward_shape: Literal["linear", "squared", "quadratic"] = "quadratic"
    """env reward: minus the weighted measured error, its square, or minus its squared Euclidean norm
    ("quadratic": the policy then minimises the mean squared error, what an RMS figure measures)"""
    episode_length: Annotated[int, Option(low=1, high=MAX_TIMESTEPS)] = EPISODE_LENGTH
    """targets per episode"""
    workspace_half_width_mm: Annotated[float | None, Option(low=1e-3, high=MAX_DOMAIN_HALF_WIDTH_MM)] = None
    """training targets drawn over |x|, |y| <= this [mm] (None: the robot's calibration square, 60 mm
    for the paper's robot)"""
    gamma: Annotated[float, Option(high=1.0)] = 0.0
    """discount factor (0: a contextual bandit, each move's error depends on that move and the one before)"""
    learning_rate: Annotated[float, Option(low=1e-12, high=1.0)] = 1e-3
    """optimizer learning rate"""
    batch_size: Annotated[int, Option(low=1, high=10**6)] = 256
    """minibatch size (SAC / TD3)"""
    net_arch: Annotated[tuple[int, ...], Option(low=1, high=MAX_LAYER_UNITS)] = (64, 64)
    """hidden layers of actor and critic"""
    learning_starts: Annotated[int, Option(high=MAX_TIMESTEPS)] = 2000
    """random-action steps before the first update (SAC / TD3)"""
    train_freq: Annotated[int, Option(low=1, high=MAX_TIMESTEPS)] = 1
    """env steps between updates (SAC / TD3)"""
    ent_coef: str = "0.01"
    """SAC entropy coefficient: "auto", "auto_<initial>" or a number"""
    action_noise_std: Annotated[float, Option(high=100.0)] = 0.3
    """TD3 exploration: Gaussian action noise std (action units)"""
    gradient_steps: Annotated[int, Option(low=1, high=10**4)] = 2
    """gradient steps per update (SAC / TD3)"""
    critic: Literal["error-model", "reward-fit", "mlp"] = "error-model"
    """SAC / TD3 critic: shaped like the reward (``fourrrr.rl.parts.ErrorModelCritic``) and fitted to the
    measured error vector the reward is a norm of ("error-model", ``parts.ErrorModelSAC``), the same critic
    fitted to the scalar reward as SB3 does ("reward-fit"), or SB3's plain MLP critic ("mlp")"""
    activation: Literal["tanh", "relu"] = "tanh"
    """hidden-layer activation of actor and critic (the error field is smooth: tanh fits it with far less data)"""
    hindsight_copies: Annotated[int, Option(high=1000)] = 4
    """relabelled twins of each measurement in the replay buffer (SAC / TD3; 0: off); they cost no measurement"""
    hindsight_sigma_um: Annotated[float, Option(high=1e6)] = 15.0
    """spread of the relabelled targets about the move's target [µm] (phi: this / 112 mm)"""
    drift: bool = False
    """train in a robot that drifts, as ``FourRRR-Drift-v0`` (env options ``drift="thermal"``,
    ``observe_error=True``: the robot expands with the hall's temperature, and the policy observes the
    last measured error to follow it; its compensator then commands one move at a time)"""
    threads: Annotated[int, Option(low=1, high=1024)] = 1
    """torch threads"""
    tensorboard: str | None = None
    """log to TensorBoard under this folder (needs the tensorboard package)"""
    progress: bool = True
    """show a progress bar on stderr"""

    def __post_init__(self) -> None:
        check_fields(self)  # every number in its range, named, before any work (the CLI and the API alike)
        coef = self.ent_coef.removeprefix("auto_") if self.ent_coef.startswith("auto_") else self.ent_coef
        if coef != "auto" and not (DECIMAL.fullmatch(coef) and 0.0 <= float(coef) <= MAX_ENT_COEF):
            raise InputError(
                f"ent_coef (--ent-coef) is {self.ent_coef[:40]!r}, must be auto, auto_<number> or a number in "
                f"0..{MAX_ENT_COEF:g} (ASCII decimal)"
            )


@dataclass(frozen=True)
class RLTrainConfig(RLSettings):
    """Training settings of one policy, on its robot."""

    robot: RobotDescription = DEFAULT_ROBOT
    """the robot to train and test on (default the paper's 4RRR); the base compensator must be a model of it"""
    instrument: Instrument = DEFAULT_INSTRUMENT
    """the instrument the env reads with (SPEC §12; default the paper's tracker in the base frame); the
    base compensator must have been calibrated with it"""
    instrument_setup_seed: Annotated[int, Option(high=MAX_TRAINING_SEED)] = 0
    """the simulated setup of ``instrument`` (``measure.setup.simulated_setup``: where it stands, its
    points' mounts); unused for the paper's tracker"""

    def __post_init__(self) -> None:
        super().__post_init__()
        expect_robot(self.robot, "RLTrainConfig")
        expect_instrument(self.instrument, "RLTrainConfig")

    def instrument_options(self) -> dict:
        """The env's ``instrument`` options (none for the paper's tracker: today's env, unchanged)."""
        if self.instrument == DEFAULT_INSTRUMENT:
            return {}
        return {"instrument": self.instrument, "instrument_setup_seed": self.instrument_setup_seed}

    def setup(self) -> InstrumentSetup | None:
        """The instrument's simulated setup the env reads in (None: the paper's tracker, base frame)."""
        if self.instrument == DEFAULT_INSTRUMENT:
            return None
        from fourrrr.measure.setup import simulated_setup

        return simulated_setup(self.instrument, self.instrument_setup_seed)

    def instrument_record(self) -> dict | None:
        """The instrument as a policy file's ``source`` names it: None for the paper's tracker."""
        if self.instrument == DEFAULT_INSTRUMENT:
            return None
        return {
            "name": self.instrument.name,
            "sha256": self.instrument.sha256,
            "setup_seed": int(self.instrument_setup_seed),
        }

    def settings(self) -> dict:
        """The settings as keyword arguments, but the robot (for ``dataclasses.replace`` or a record)."""
        return {f: getattr(self, f) for f in RLSettings.__dataclass_fields__}

    def robot_record(self) -> str | None:
        """The robot as a policy file's ``training`` record names it: None for the paper's 4RRR, else its name."""
        return None if self.robot == DEFAULT_ROBOT else self.robot.name

    def half_width_mm(self) -> float:
        """The training square's half width [mm]: the option, else the robot's calibration square."""
        if self.workspace_half_width_mm is not None:
            return float(self.workspace_half_width_mm)
        return spaces_of(self.robot).workspace_half_width_mm

    def env_options(self) -> dict:
        """The options of the env (``PlanarRRR-v0``'s, less ``robot`` and ``base_compensator``) this trains in."""
        return {
            "preset": self.preset,
            "backend": self.backend,
            "action_scale_rad": self.action_scale_rad,
            "reward_scale_mm": self.reward_scale_mm,
            "reward_shape": self.reward_shape,
            "episode_length": self.episode_length,
            "workspace_half_width_mm": self.half_width_mm(),
            **({"drift": "thermal", "observe_error": True} if self.drift else {}),
        }
