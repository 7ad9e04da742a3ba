"""What the multi-robot study's numbers depend on, besides the code: :class:`StudyConfig`."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

from fourrrr.compensation.residual_mlp import DEFAULTS as HP
from fourrrr.compensation.residual_mlp import HYPERPARAMETERS, Hyperparameters
from fourrrr.errors import InputError
from fourrrr.measure.instrument import (
    DEFAULT_INSTRUMENT,
    PAPER_INSTRUMENT,
    Instrument,
    expect_instrument,
    instrument_text,
    parse_instrument_toml,
)
from fourrrr.model.description import DEFAULT_ROBOT, PAPER_ROBOT, RobotDescription, expect_robot
from fourrrr.rl.config import RLTrainConfig

STUDY_FORMAT = 1
RL_STEPS = RLTrainConfig.total_timesteps  # one policy per robot, trained as train_rl.py trains one seed
MAX_ROBOTS = 10_000  # drawn robots a study may ask for (a day of report on a cluster) [-]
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
    instrument: Instrument = DEFAULT_INSTRUMENT  # reads every campaign (``fourrrr report --instrument``)
    instrument_source: str = PAPER_INSTRUMENT  # how the command line named it (a shipped name or a file)
    setup_seed: int = 0  # its simulated setups: the featured robot's from this, robot k's from [this, k]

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
        expect_instrument(self.instrument, "StudyConfig")
        if self.rl and self.instrument != DEFAULT_INSTRUMENT:
            raise InputError(
                "--rl trains on the paper's tracker in the base frame; with --instrument, train the policy "
                "with python training/train_rl.py --base MODEL --instrument FILE"
            )

    @property
    def lab(self) -> bool:
        """Whether a lab's instrument (not the paper's tracker) reads the campaigns."""
        return self.instrument != DEFAULT_INSTRUMENT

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
        skip = ("robot", "robot_source", "instrument", "instrument_source", "setup_seed")
        d = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in skip}
        d["curve_budgets"] = list(self.curve_budgets)
        if self.lab:  # the paper's tracker: today's study.json, unchanged
            d.update(
                instrument=self.instrument.name, instrument_sha256=self.instrument.sha256, setup_seed=self.setup_seed
            )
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
    instrument: str | None = None  # the instrument file's TOML text (SPEC §12); None: the paper's tracker
    setup_seed: int = 0  # its simulated setups (``evaluation.instrument_study.simulated_lab``)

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
            instrument=instrument_text(cfg.instrument) if cfg.lab else None,
            setup_seed=int(cfg.setup_seed),
        )

    def key_params(self, *names: str) -> dict[str, Any]:
        """The named fields as the JSON a cache key hashes (the hyper-parameters as a dict); a lab's
        instrument and its setup seed join every key (the paper's tracker: today's keys)."""
        out = {k: asdict(self.training) if k == "training" else getattr(self, k) for k in names}
        if self.instrument is not None:
            out.update(instrument=self.instrument, setup_seed=self.setup_seed)
        return out

    def lab(self, robot_seed: int | None):
        """The simulated lab of robot ``robot_seed`` (``evaluation.instrument_study.simulated_lab``), None
        for the paper's tracker."""
        from fourrrr.evaluation.instrument_study import simulated_lab

        return simulated_lab(self.instrument_description(), self.setup_seed, robot_seed)

    def instrument_description(self) -> Instrument | None:
        """The instrument (None: the paper's tracker)."""
        return None if self.instrument is None else parse_instrument_toml(self.instrument, "the study's instrument")
