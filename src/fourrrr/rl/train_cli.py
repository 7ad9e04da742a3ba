"""RL fine-tuning's command line (``python training/train_rl.py``, ``fourrrr train-rl``).

Residual policy learning on the 4RRR, CleanRL style: one dataclass of arguments, each field an option (``fourrrr.console.parse_config``).

A policy (SAC by default; TD3 / PPO selectable) adds a joint-space correction to the base
compensator (the residual MLP of ``models/``), trained in ``FourRRR-v0`` from measured errors;
then every policy and its base alone are tested on P1..P8, each approached from random
previous targets, open loop, and compared over the training seeds with the measurement budget
and the repeatability floor. SAC / TD3 learn with hindsight twins of every measurement and a
critic shaped like the reward, fitted to the measured error vector (``fourrrr.rl.parts``;
``--critic mlp --hindsight-copies 0 --activation relu`` is plain SB3).

    python training/train_rl.py                                  # 3 seeds, saves runs/rl_policy.json (+ files beside)
    python training/train_rl.py --total-timesteps 5000 --seeds 0 --out /tmp/p.json
    python training/train_rl.py --algorithm TD3 --tensorboard runs/   # needs pip install -e ".[tensorboard]"
    python training/train_rl.py --robot robots/3rrr-120.toml --base my_3rrr_model.json --out 3rrr_policy.json

``--robot FILE`` (a robot description file, SPEC §11, or a shipped name: ``3rrr-120``, ``4rrr-asym``)
trains in ``PlanarRRR-v0`` on that robot; the base compensator must be a model of it (its file
records its robot). Without it the robot is the paper's 4RRR (``FourRRR-v0``).

All logic lives in ``fourrrr.rl``; the training settings are ``fourrrr.rl.RLTrainConfig``'s fields.
The saved policy is ``PATH.json`` with, beside it, the actor's weights as plain tensors (what
``fourrrr compensate`` loads, nothing unpickled) and SB3's zip, kept only to resume training
(``fourrrr.rl.load_sb3_for_training(PATH, trust=True)``: it unpickles, so only for your own files).
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass, fields
from typing import Annotated

from fourrrr import rl
from fourrrr.console import MAX_TRAINING_SEED, Option, parse_config
from fourrrr.errors import InputError
from fourrrr.measure.instrument import Instrument
from fourrrr.model.description import RobotDescription


@dataclass(frozen=True)
class Args(rl.RLSettings):
    seed: Annotated[int, Option(hidden=True)] = 0  # the study trains one policy per --seeds entry
    robot: str | None = None
    """robot description file (SPEC §11) or shipped name (``3rrr-120``, ``4rrr-asym``) to train and
    test on; default the paper's 4RRR (the base compensator must be a model of this robot)"""
    instrument: str | None = None
    """instrument file (TOML, SPEC §12) or shipped name the env reads with, in its own frame, standing in
    the simulated setup --setup-seed draws; the base compensator must have been calibrated
    with it (fourrrr calibrate --instrument); default the paper's tracker in the base frame"""
    setup_seed: Annotated[int, Option(high=MAX_TRAINING_SEED)] = 0
    """the simulated setup of --instrument (where it stands, its points' mounts; as ``fourrrr measure
    --setup-seed`` draws it): that of the campaign the base was calibrated from, for a simulated lab"""
    out: Annotated[str, Option(aliases=("-o",))] = rl.DEFAULT_OUT
    """where the first seed's policy goes: PATH.json (metadata), the actor's weights and the SB3 zip beside it,
    content-addressed (PATH-<sha16>.pt, PATH-<sha16>.zip); empty: do not save"""
    seeds: Annotated[tuple[int, ...], Option(high=MAX_TRAINING_SEED)] = (0, 1, 2)
    """training seeds (SB3, env and evaluation streams); the figures are mean ± std over them"""
    base: str = rl.DEFAULT_BASE
    """base compensator file the policy corrects (any fourrrr compensator)"""
    approaches: Annotated[int, Option(high=10**6)] = rl.APPROACHES
    """approaches of each held-out point from random previous targets in the test"""
    evaluate: bool = True
    """run the held-out test and the repeatability floor after training"""
    workers: Annotated[int, Option(high=1024)] = 0
    """seeds trained in parallel, one process each (0: one per CPU core)"""


def check_args(args: Args) -> tuple[RobotDescription, Instrument]:
    """Refuse, before any training, what would only fail after minutes or not at all; returns the
    robot ``--robot`` and the instrument ``--instrument`` name (their one resolution: the library is
    handed the descriptions)."""
    from fourrrr.compensation import load_compensator, model_files, recorded_robot
    from fourrrr.io.files import check_output
    from fourrrr.measure.choices import check_choices
    from fourrrr.measure.instrument import load_instrument
    from fourrrr.model.description import load_robot

    robot = load_robot(args.robot)  # a bad robot file: one line, before anything else
    instrument = load_instrument(args.instrument)
    check_choices(args, ("preset", "backend"))
    base_robot = recorded_robot(args.base)
    if base_robot != robot:
        raise InputError(
            f"--base {args.base} is a model of robot {base_robot.name!r} (sha256 {base_robot.sha256[:16]}), "
            f"not of {'--robot ' + repr(robot.name) if args.robot is not None else 'the paper robot (no --robot)'} "
            f"(sha256 {robot.sha256[:16]})"
        )
    # a base calibrated with another instrument (or with one, and no --instrument): one line naming both
    base = load_compensator(args.base, robot=robot, instrument=instrument)
    if base.kind == rl.KIND:  # a policy is trained on a model, never on another policy
        raise InputError(
            f"--base {args.base} is an {rl.KIND} file; the base must be a model (a residual-mlp, geometric, ...)"
        )
    trained_on = (getattr(base, "meta", None) or {}).get("source", {}).get("preset")
    if trained_on is not None and trained_on != args.preset:  # allowed (the benchmark's backlash task does it), said
        print(
            f"train_rl.py: --base {args.base} was trained on preset {trained_on!r}; the policy trains and is "
            f"scored on --preset {args.preset!r}",
            file=sys.stderr,
        )
    # the numbers' ranges: on the fields, refused when Args is made (console.check_fields)
    if not args.seeds:
        raise InputError(f"--seeds {args.seeds} must be one or more non-negative integers")
    if args.out:
        if not args.out.endswith(".json"):
            raise InputError(f"--out {args.out!r} must end in .json (the actor and SB3 files go beside it)")
        inputs: list[str | os.PathLike] = [*model_files(args.base), *(f for f in (args.robot, args.instrument) if f)]
        check_output(args.out, "policy file", inputs=inputs)
    return robot, instrument


def main(args: Args) -> int:
    robot, instrument = check_args(args)
    cfg = rl.RLTrainConfig(
        **{f.name: getattr(args, f.name) for f in fields(rl.RLSettings)},
        robot=robot,
        instrument=instrument,
        instrument_setup_seed=args.setup_seed,
    )
    rl.run_study(
        base_file=args.base,
        out=args.out or None,
        seeds=tuple(args.seeds),
        approaches=args.approaches,
        evaluate=args.evaluate,
        config=cfg,
        workers=args.workers or None,
    )
    return 0


def cli(argv: list[str] | None = None, prog: str = "train_rl.py") -> int:
    """Parse ``argv`` (default: the command line) into :class:`Args` and run :func:`main`; bad input is
    one line and exit code 2."""
    from fourrrr.console import run_reporting_errors
    from fourrrr.measure.choices import choices_text

    description = (
        f"{__doc__.splitlines()[0]}\n\n{choices_text('preset', 'backend')}\n--algorithm: one of {', '.join(rl.ALGOS)}"
    )
    return run_reporting_errors(prog, main, parse_config(Args, argv, prog, description))
