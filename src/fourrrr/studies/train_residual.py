"""The main job's command line (``python training/train_residual.py``, ``fourrrr train-residual``).

Train the residual-MLP compensator and tell the whole story (campaign -> calibrate -> train ->
evaluate on P1..P8 -> Table V), CleanRL style: one dataclass of arguments, each field an option (``fourrrr.console.parse_config``).

    python training/train_residual.py                       # the embedded "paper" robot, pymunk, 48 poses
    python training/train_residual.py --robot 3rrr-120 --out /tmp/3rrr.json   # a shipped robot, or a .toml file
    python training/train_residual.py --measurements lab.csv --robot lab.toml --out lab-model.json
    python training/train_residual.py --learning-curve      # budget study with the floors, writes PNGs

All logic lives in ``fourrrr.studies.story``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Annotated, Literal

from fourrrr.compensation.residual_mlp import HYPERPARAMETERS, Hyperparameters
from fourrrr.compensation.residual_mlp.schema import MAX_SUPPORT_POINTS
from fourrrr.console import MAX_TRAINING_SEED, Option, parse_config
from fourrrr.errors import InputError
from fourrrr.io.shipped import DEFAULT_CURVE_PNG, DEFAULT_RESIDUAL_OUT
from fourrrr.model.description import RobotDescription
from fourrrr.studies.config import MAX_ROBOTS


@dataclass(frozen=True)
class Args(Hyperparameters):  # epochs, ensemble, hidden, harmonics, lr, weight_decay
    robot: str | None = None
    """robot description: a shipped name (paper-4rrr, 3rrr-120, 4rrr-asym) or a .toml file (SPEC §11); default the paper's 4RRR"""
    preset: str = "paper"
    """robot preset to simulate, a name of robots.PRESETS: "paper", the paper's robot with its reducers' dead band;
    "paper-no-backlash", the same without it (the shipped models' robot); on --robot either draws its errors with
    the paper's tolerances"""
    robot_seed: int | None = None
    """draw robot N of the preset's kind (default: the embedded robot)"""
    seed: Annotated[int, Option(high=MAX_TRAINING_SEED)] = 0
    """servo-noise, tracker-noise and network-initialisation seed"""
    backend: str = "pymunk"
    """simulator, a name of robots.BACKENDS: pymunk rigid-body simulation or the analytic compliant equilibrium"""
    plan: str = "paper48"
    """named calibration plan, a name of measure.PLANS (ignored when --budget is given)"""
    budget: Annotated[int | None, Option(low=1, high=MAX_SUPPORT_POINTS)] = None
    """measurement budget: this many Halton poses over the 120 mm square instead of --plan (48 = paper grid)"""
    measurements: str | None = None
    """train from a lab's measurement CSV (SPEC §10) instead of the simulator (no evaluation then)"""
    instrument: str | None = None
    """the instrument that read --measurements, or that reads the simulated campaign (standing in the setup
    --setup-seed draws): a shipped name (paper-tracker, tracker-1smr, tracker-2smr, camera-3marker) or a
    .toml file (SPEC §12); its frame and mounts are registered, the model commands targets in its frame and
    a simulated robot is scored at the tool point there; default the paper's tracker in the base frame"""
    setup_seed: int = 0
    """the simulated instrument's setup (where it stands, its points' mounts; ``fourrrr measure
    --setup-seed``); robot --robot-seed K: setup [N, K]"""
    out: Annotated[str, Option(aliases=("-o",))] = DEFAULT_RESIDUAL_OUT
    """where the model goes: PATH.json (metadata) and PATH-<sha16>.pt (weights) beside it, relative to the working
    directory (never inside the installed package, whose shipped model is read as models/residual_mlp.json); empty
    string: do not save"""
    variant: Literal["structured", "pose"] = "structured"
    """which MLP variant to save: per-chain joint-space (structured) or plain pose-space"""
    progress: bool = True
    """show progress bars on stderr"""
    learning_curve: bool = False
    """run the learning-curve study instead (held-out and dense-grid error vs budget, the floors beside
    them, >= 5 robots) and write its PNG, a coverage PNG beside it, its table and JSON"""
    curve_budgets: Annotated[tuple[int, ...], Option(low=1, high=MAX_SUPPORT_POINTS)] = (48, 100, 200, 400, 1600)
    """budgets of the learning curve [poses]"""
    curve_seeds: Annotated[int, Option(low=1, high=MAX_ROBOTS)] = 5
    """robots (robot_seed 0..N-1) of the learning curve"""
    curve_png: str = DEFAULT_CURVE_PNG
    """where the learning-curve PNG goes (its table, study JSON and coverage PNG beside it)"""


def check_args(args: Args) -> RobotDescription:
    """Refuse, before any work, what the library would only find late or not at all; returns the
    robot ``--robot`` names (its one resolution: the library is handed the description)."""
    from fourrrr.io.files import check_output
    from fourrrr.measure.choices import check_choices
    from fourrrr.model.description import load_robot

    robot = load_robot(args.robot)  # a robot file that cannot describe a robot: one line, before anything runs
    if args.instrument is not None:
        from fourrrr.measure.instrument import load_instrument

        load_instrument(args.instrument)  # a bad instrument file: one line, before anything runs
    check_choices(args)  # --plan, --preset, --backend against their registries
    # the numbers' ranges: on Args' fields, refused when it is made (console.check_fields)
    if args.out:
        if not args.out.endswith(".json"):
            raise InputError(f"--out {args.out!r} must end in .json (the weights go beside it)")
        check_output(args.out, "model file", inputs=[args.measurements, args.robot, args.instrument])
    if args.learning_curve:
        from pathlib import Path

        png = Path(args.curve_png)
        check_output(png, "learning-curve figure")
        for path, what in (
            (png.with_name(png.stem + "_coverage.png"), "coverage figure"),
            (png.with_suffix(".md"), "learning-curve table"),
            (png.with_suffix(".study.json"), "learning-curve study"),
        ):
            check_output(path, what)
    return robot


def main(args: Args) -> int:
    from fourrrr.measure.instrument import load_instrument
    from fourrrr.studies import story as pipeline

    robot = check_args(args)
    a = asdict(args)
    if args.learning_curve:
        learning_curve(args, robot, {k: a[k] for k in HYPERPARAMETERS})
        return 0
    pipeline.run_story(
        robot=robot,
        preset=args.preset,
        robot_seed=args.robot_seed,
        seed=args.seed,
        backend=args.backend,
        plan=args.plan,
        budget=args.budget,
        measurements=args.measurements,
        instrument=None if args.instrument is None else load_instrument(args.instrument),
        setup_seed=args.setup_seed,
        out=args.out,
        variant=args.variant,
        hp=Hyperparameters(**{k: a[k] for k in HYPERPARAMETERS}),
        progress=args.progress,
    )
    return 0


def learning_curve(args: Args, robot: RobotDescription, training: dict) -> dict:
    """``--learning-curve``: the accuracy study over the budgets (robots 0..curve_seeds-1, held-out
    P1..P8 with 10 moves and the dense grid, floors beside them); writes the curve figure at
    ``curve_png``, the coverage figure beside it, and the study's JSON and table."""
    from pathlib import Path

    from fourrrr.io.files import atomic_write_text
    from fourrrr.measure.instrument import load_instrument
    from fourrrr.studies import accuracy, accuracy_figures

    png = Path(args.curve_png)
    result = accuracy.accuracy_study(
        range(args.curve_seeds),
        (0,),
        budgets=args.curve_budgets,
        robot=robot,
        preset=args.preset,
        backend=args.backend,
        training=training,
        out_json=png.with_suffix(".study.json"),
        progress=args.progress,
        instrument=None if args.instrument is None else load_instrument(args.instrument),
        setup_seed=args.setup_seed,
    )
    table = accuracy.format_table(result)
    atomic_write_text(png.with_suffix(".md"), table + "\n", "learning-curve table")
    summary = accuracy.write_summary(result, png.with_name(png.stem + "_summary.json"))
    written = [summary, *accuracy_figures.curve_figure(result, png)]
    written += accuracy_figures.coverage_figure(result, png.with_name(png.stem + "_coverage.png"))
    print(table)
    print("wrote " + ", ".join(str(p) for p in [png.with_suffix(".study.json"), png.with_suffix(".md"), *written]))
    return result


def cli(argv: list[str] | None = None, prog: str = "train_residual.py") -> int:
    """Parse ``argv`` (default: the command line) into :class:`Args` and run :func:`main`; bad input is
    one line and exit code 2."""
    from fourrrr.console import run_reporting_errors
    from fourrrr.measure.choices import choices_text

    description = f"{__doc__.splitlines()[0]}\n\n{choices_text()}"
    return run_reporting_errors(prog, main, parse_config(Args, argv, prog, description))
