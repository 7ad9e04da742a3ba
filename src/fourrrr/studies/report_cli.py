"""The ``fourrrr report`` command line (also ``python -m fourrrr.studies.report``): its options, and
running the study (:mod:`fourrrr.studies.runner`) then writing the report (:mod:`fourrrr.studies.report`)."""

from __future__ import annotations

import argparse
import os
import time

from fourrrr.errors import InputError
from fourrrr.studies.config import MAX_ROBOTS, QUICK_RL_STEPS, RL_STEPS, StudyConfig
from fourrrr.studies.engines import CLI_ENGINES
from fourrrr.studies.figures import FIGURES
from fourrrr.studies.report import __doc__ as REPORT_DOC
from fourrrr.studies.report import write_report
from fourrrr.studies.runner import run_study

# --- command line -------------------------------------------------------------------------------


def add_arguments(p: argparse.ArgumentParser) -> None:
    from fourrrr.console import MAX_WORKERS, counting_int
    from fourrrr.robots.presets import BACKENDS, PRESETS

    p.add_argument(
        "--robot",
        default="paper-4rrr",
        metavar="FILE",
        help="robot description file (TOML, SPEC §11) or shipped robot name (default: paper-4rrr)",
    )
    p.add_argument(
        "--preset",
        default="paper",
        choices=PRESETS,
        help="robot preset: its errors (default: paper, with its reducers' dead band; paper-no-backlash without)",
    )
    p.add_argument(
        "--robots",
        type=counting_int(1, MAX_ROBOTS),
        default=None,
        help="drawn robots of the preset in the multi-robot study (default 3; --quick: 1)",
    )
    p.add_argument(
        "-o",
        "--out",
        default=None,
        help="report folder (default: reports/<preset> for the paper's robot, reports/<robot>-<preset> for "
        "another; --quick adds -quick)",
    )
    p.add_argument(
        "--backend",
        default="pymunk",
        choices=BACKENDS,
        help="simulator for every robot (default pymunk; analytic agrees to ~µm)",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="tiny budgets for tests: 60 epochs, ensemble 2, 9x9 maps, 2 learning-curve budgets",
    )
    p.add_argument(
        "--workers",
        type=counting_int(1, MAX_WORKERS),
        default=None,
        help="worker processes (default: $FOURRRR_WORKERS, else all CPU cores; --engine dask: the LocalCluster's, default 2)",
    )
    p.add_argument(
        "--engine",
        choices=CLI_ENGINES,
        default=None,
        help="where the jobs run: local (a process pool, the default) or dask (a Dask cluster: --address, "
        "else a LocalCluster on 127.0.0.1)",
    )
    p.add_argument(
        "--address",
        default=None,
        metavar="tcp://HOST:PORT",
        help="a running Dask scheduler to run the jobs on (implies --engine dask)",
    )
    p.add_argument("--models-dir", default="models", help="where to look for trained RL policies (default models/)")
    p.add_argument(
        "--rl",
        action="store_true",
        help="train an RL policy for every robot of the study, as jobs of the study (minutes per robot; "
        "cached and resumed like the rest); models/ is then not looked at",
    )
    p.add_argument(
        "--rl-steps",
        type=counting_int(1, 10**8),
        default=None,
        help=f"env steps per robot's policy with --rl (default {RL_STEPS:,}; --quick: {QUICK_RL_STEPS})",
    )
    p.add_argument(
        "--instrument",
        default=None,
        metavar="FILE",
        help="read every campaign with this instrument (SPEC §12: a TOML file or a shipped name) in its own "
        "frame, standing in a simulated setup; every error is then the tool point's in that frame "
        "(default: the paper's tracker in the base frame)",
    )
    p.add_argument(
        "--setup-seed",
        type=counting_int(0, 2**32 - 1),
        default=0,
        help="the instrument's simulated setups: the featured robot's from N, robot k's from [N, k] (default 0)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def run(args: argparse.Namespace) -> int:
    from fourrrr.io.files import check_output_folder, name_for_path
    from fourrrr.measure.instrument import DEFAULT_INSTRUMENT, PAPER_INSTRUMENT, load_instrument
    from fourrrr.model.description import PAPER_ROBOT, load_robot

    if args.address is not None:  # its scheme and form, before any work (the connection comes later)
        from fourrrr.studies.engines import check_address

        check_address(args.address)
    if os.path.lexists(args.models_dir) and not os.path.isdir(args.models_dir):  # it was silently ignored
        raise InputError(f"--models-dir {args.models_dir}: not a folder (where trained RL policies are looked for)")
    desc = load_robot(args.robot)  # the one resolution of --robot: a bad robot file is refused before any work
    instrument = load_instrument(args.instrument)  # and of --instrument
    robots = args.robots if args.robots is not None else (1 if args.quick else 3)
    source = PAPER_ROBOT if args.robot is None else str(args.robot)
    kw = dict(
        robot=desc,
        robot_source=source,
        preset=args.preset,
        robots=robots,
        backend=args.backend,
        models_dir=args.models_dir,
    )
    kw["rl"] = bool(args.rl)
    lab = instrument != DEFAULT_INSTRUMENT
    if lab:
        kw.update(instrument=instrument, instrument_source=str(args.instrument), setup_seed=int(args.setup_seed))
    if args.rl_steps is not None:
        kw["rl_steps"] = int(args.rl_steps)
    cfg = StudyConfig.quick_config(**kw) if args.quick else StudyConfig(**kw)
    # names from a robot or instrument file: one safe path component each, the folder stays under reports/
    stem = args.preset if source == PAPER_ROBOT else f"{name_for_path(desc.name)}-{args.preset}"
    if lab:
        stem += f"-{name_for_path(instrument.name)}" if instrument.name != PAPER_INSTRUMENT else "-instrument"
    out = check_output_folder(args.out or f"reports/{stem}{'-quick' if args.quick else ''}", "report folder")
    t0 = time.perf_counter()
    run_study(cfg, out, workers=args.workers, progress=not args.no_progress, engine=args.engine, address=args.address)
    path = write_report(out)
    print(f"wrote {path} and {len(FIGURES)} figures in {time.perf_counter() - t0:.1f} s")
    return 0


def main(argv: list[str] | None = None) -> int:
    from fourrrr.console import OneLineParser, run_reporting_errors

    p = OneLineParser(prog="python -m fourrrr.studies.report", description=REPORT_DOC.split("\n\n")[0])
    add_arguments(p)
    return run_reporting_errors("python -m fourrrr.studies.report", run, p.parse_args(argv))
