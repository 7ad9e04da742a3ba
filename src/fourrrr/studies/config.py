"""What the multi-robot study's numbers depend on, besides the code: :class:`StudyConfig`."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

from fourrrr.compensation.residual_mlp import DEFAULTS as HP
from fourrrr.compensation.residual_mlp import HYPERPARAMETERS, Hyperparameters
from fourrrr.model.description import DEFAULT_ROBOT, PAPER_ROBOT, RobotDescription, expect_robot
from fourrrr.rl.config import RLTrainConfig

STUDY_FORMAT = 1
RL_STEPS = RLTrainConfig.total_timesteps  # one policy per robot, trained as train_rl.py trains one seed
QUICK_RL_STEPS = 300  # --quick: enough to run every stage of the training, no more


@dataclass(frozen=True)
class StudyConfig:
    """Everything the study's numbers depend on (besides the code)."""

    robot: RobotDescription = DEFAULT_ROBOT  # the robot, resolved once by the command line
    robot_source: str = PAPER_ROBOT  # how it was named there: a shipped robot or a robot file (TOML)
    preset: str = "paper"
    robots: int = 3
    backend: str = "pymunk"
    plan: str = "paper48"
    featured_seed: int = 0
    epochs: int = HP.epochs
    ensemble: int = HP.ensemble
    hidden: int = HP.hidden
    harmonics: int = HP.harmonics
    lr: float = HP.lr
    weight_decay: float = HP.weight_decay
    select: bool = HP.select
    map_grid: int = 33
    map_half_width_mm: float | None = None  # None: the robot's study square (the paper's: 80 mm)
    curve_budgets: tuple[int, ...] = (24, 48, 100, 200)
    curve_seeds: int = 3
    iso_cycles: int = 30
    gesi_grid: int = 41
    models_dir: str = "models"
    rl: bool = False  # train an RL policy for every robot of the study (``fourrrr report --rl``)
    rl_steps: int = RL_STEPS  # env steps (tracker measurements) per robot's policy
    quick: bool = False

    @classmethod
    def quick_config(cls, preset: str = "paper", robots: int = 1, **kw) -> StudyConfig:
        """Tiny budgets for tests: few epochs, coarse grids (the same ones as ``test_train_residual``)."""
        base: dict[str, Any] = dict(
            preset=preset,
            robots=robots,
            epochs=60,
            ensemble=2,
            hidden=4,
            harmonics=6,
            map_grid=9,
            curve_budgets=(24, 48),
            curve_seeds=1,
            iso_cycles=5,
            gesi_grid=11,
            rl_steps=QUICK_RL_STEPS,
            quick=True,
        )
        base.update(kw)
        return cls(**base)

    def __post_init__(self) -> None:
        expect_robot(self.robot, "StudyConfig")

    def map_half_width(self) -> float:
        """Half width of the error maps [mm]: ``map_half_width_mm``, else the robot's study square."""
        if self.map_half_width_mm is not None:
            return float(self.map_half_width_mm)
        return self.robot.workspace.half_width_mm

    def training(self) -> Hyperparameters:
        """The residual MLP's hyper-parameters of this study."""
        return Hyperparameters(**{k: getattr(self, k) for k in HYPERPARAMETERS})

    def to_dict(self) -> dict:
        """study.json's ``config``: the robot as it was named (its numbers are study.json's ``robot``)."""
        d = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("robot", "robot_source")}
        d["curve_budgets"] = list(self.curve_budgets)
        return {"robot": self.robot_source, **d}


@dataclass(frozen=True)
class JobConfig:
    """What a study's job computes from, typed (it travels to the worker with the job, pickled by the
    engine, never read from a file): the robot as its description's numbers, the preset, backend and
    plan, the residual MLP's hyper-parameters and the grids. :meth:`key_params` is the part of a job's
    cache key that comes from it."""

    robot: dict[str, Any]  # RobotDescription.to_dict(): the robot's numbers, so they are in the cache key
    preset: str
    backend: str
    plan: str
    training: Hyperparameters
    iso_cycles: int
    map_grid: int
    map_half_width_mm: float
    curve_seeds: int
    rl_steps: int = RL_STEPS  # env steps of a policy trained in the study (``fourrrr report --rl``)

    @classmethod
    def of(cls, cfg: StudyConfig) -> JobConfig:
        return cls(
            robot=cfg.robot.to_dict(),
            preset=cfg.preset,
            backend=cfg.backend,
            plan=cfg.plan,
            training=cfg.training(),
            iso_cycles=cfg.iso_cycles,
            map_grid=cfg.map_grid,
            map_half_width_mm=cfg.map_half_width(),
            curve_seeds=cfg.curve_seeds,
            rl_steps=int(cfg.rl_steps),
        )

    def key_params(self, *names: str) -> dict[str, Any]:
        """The named fields as the JSON a cache key hashes (the hyper-parameters as a dict)."""
        return {k: asdict(self.training) if k == "training" else getattr(self, k) for k in names}
