"""The main job's command line (``python training/train_residual.py``, ``fourrrr train-residual``).

Train the residual-MLP compensator and tell the whole story (campaign -> calibrate -> train ->
evaluate on P1..P8 -> Table V), CleanRL style: one dataclass of arguments, read by tyro.

    python training/train_residual.py                       # the embedded "paper" robot, pymunk, 48 poses
    python training/train_residual.py --robot 3rrr-120 --out /tmp/3rrr.json   # a shipped robot, or a .toml file
    python training/train_residual.py --measurements lab.csv --robot lab.toml --out models/lab.json
    python training/train_residual.py --learning-curve      # budget study, ~3-5 min, writes a PNG

All logic lives in ``fourrrr.studies.story``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Literal

import tyro

from fourrrr.compensation.residual_mlp import HYPERPARAMETERS, Hyperparameters
from fourrrr.errors import InputError


@dataclass
class Args(Hyperparameters):  # epochs, ensemble, hidden, harmonics, lr, weight_decay
    robot: str | None = None
    """robot description: a shipped name (paper-4rrr, 3rrr-120, 4rrr-asym) or a .toml file (SPEC §11); default the paper's 4RRR"""
    preset: Literal["paper", "nominal"] = "paper"
    """robot preset to simulate (on --robot: "paper" draws its errors with the paper's tolerances)"""
    robot_seed: int | None = None
    """draw robot N of the preset's kind (default: the embedded robot)"""
    seed: int = 0
    """servo-noise, tracker-noise and network-initialisation seed"""
    backend: Literal["pymunk", "analytic"] = "pymunk"
    """pymunk rigid-body simulation or the analytic compliant equilibrium"""
    plan: Literal["paper48", "varied-phi"] = "paper48"
    """named 48-pose calibration plan (ignored when --budget is given)"""
    budget: int | None = None
    """measurement budget: this many Halton poses over the 120 mm square instead of --plan (48 = paper grid)"""
    measurements: str | None = None
    """train from a lab's measurement CSV (SPEC §10) instead of the simulator (no evaluation then)"""
    out: str = "models/residual_mlp.json"
    """where the model goes: PATH.json (metadata) and PATH-<sha16>.pt (weights) beside it; empty string: do not save"""
    variant: Literal["structured", "pose"] = "structured"
    """which MLP variant to save: per-chain joint-space (structured) or plain pose-space"""
    progress: bool = True
    """show progress bars on stderr"""
    learning_curve: bool = False
    """run the learning-curve study instead (held-out error vs budget, >= 5 robots) and write a PNG"""
    curve_budgets: tuple[int, ...] = (24, 48, 100, 200, 400)
    """budgets of the learning curve [poses]"""
    curve_seeds: int = 5
    """robots (robot_seed 0..N-1) of the learning curve"""
    curve_png: str = "models/learning_curve.png"
    """where the learning-curve PNG goes"""


def check_args(args: Args) -> None:
    """Refuse, before any work, what the library would only find late or not at all."""
    from fourrrr.io.files import check_output
    from fourrrr.model.description import load_robot

    load_robot(args.robot)  # a robot file that cannot describe a robot: one line, before anything runs
    for name in ("seed", "robot_seed", "budget", "curve_seeds"):
        value = getattr(args, name)
        if value is not None and value < 0:
            raise InputError(f"--{name.replace('_', '-')} is {value}, must be a non-negative integer")
    if args.out:
        if not args.out.endswith(".json"):
            raise InputError(f"--out {args.out!r} must end in .json (the weights go beside it)")
        check_output(args.out, "model file", inputs=[args.measurements, args.robot])
    if args.learning_curve:
        check_output(args.curve_png, "learning-curve figure")


def main(args: Args) -> int:
    from fourrrr.studies import story as pipeline

    check_args(args)
    a = asdict(args)
    common = {k: a[k] for k in (*HYPERPARAMETERS, "progress")}
    if args.learning_curve:
        pipeline.learning_curve(
            args.curve_budgets,
            args.curve_seeds,
            args.curve_png,
            robot=args.robot,
            preset=args.preset,
            backend=args.backend,
            **common,
        )
        return 0
    pipeline.run_story(
        robot=args.robot,
        preset=args.preset,
        robot_seed=args.robot_seed,
        seed=args.seed,
        backend=args.backend,
        plan=args.plan,
        budget=args.budget,
        measurements=args.measurements,
        out=args.out,
        variant=args.variant,
        **common,
    )
    return 0


def cli(argv: list[str] | None = None, prog: str = "train_residual.py") -> int:
    """Parse ``argv`` (default: the command line) into :class:`Args` and run :func:`main`; bad input is
    one line and exit code 2."""
    from fourrrr.console import run_reporting_errors

    return run_reporting_errors(prog, main, tyro.cli(Args, args=argv, prog=prog))
