"""The options several ``fourrrr`` commands share (robot, preset, instrument, setup) and what they build."""

from __future__ import annotations

import argparse

from fourrrr.console import SEED
from fourrrr.robots.presets import BACKENDS, PRESETS


def robot_description(args: argparse.Namespace):
    """The robot description ``--robot`` names (a shipped name or a TOML file; default the paper's)."""
    from fourrrr.model.description import load_robot

    return load_robot(args.robot)


def robot_from_args(args: argparse.Namespace):
    """The simulated robot that the options of :func:`add_robot_args` describe."""
    from fourrrr.robots.presets import make_robot

    return make_robot(
        args.preset,
        backend=args.backend,
        seed=args.seed,
        nongeometric=not args.no_nongeometric,
        robot_seed=args.robot_seed,
        robot=robot_description(args),
    )


def add_robot_file_arg(p: argparse.ArgumentParser, what: str = "the robot") -> None:
    from fourrrr.model.description import PAPER_ROBOT, ROBOT_FILES

    _add_file_arg(p, "--robot", f"{what}: a robot description file (TOML, SPEC §11) or a shipped robot", ROBOT_FILES,
                  f"{PAPER_ROBOT}, the paper's 4RRR")  # fmt: skip


def _add_file_arg(p: argparse.ArgumentParser, flag: str, what: str, shipped, default: str) -> None:
    """``flag FILE``: a file of the user's or one of the ``shipped`` names (None: ``default``)."""
    p.add_argument(flag, default=None, metavar="FILE", help=f"{what} ({', '.join(shipped)}; default: {default})")


def instrument_from_args(args: argparse.Namespace):
    """The instrument ``--instrument`` names (a shipped name or a TOML file; default the paper's tracker)."""
    from fourrrr.measure.instrument import load_instrument

    return load_instrument(getattr(args, "instrument", None))


def add_instrument_arg(p: argparse.ArgumentParser, what: str) -> None:
    from fourrrr.measure.instrument import INSTRUMENT_FILES, PAPER_INSTRUMENT

    _add_file_arg(p, "--instrument", f"{what}: an instrument file (TOML, SPEC §12) or a shipped instrument",
                  INSTRUMENT_FILES, f"{PAPER_INSTRUMENT}, the paper's tracker in the base frame")  # fmt: skip


def lab_setup(args: argparse.Namespace):
    """The simulated setup ``--instrument``, ``--setup-seed`` and ``--placement`` describe; None for the
    paper's tracker in the base frame (the commands' paths of today)."""
    from fourrrr.measure.setup import simulated_setup

    instrument = instrument_from_args(args)
    if instrument.paper_layout and args.placement is None:
        return None
    return simulated_setup(instrument, args.setup_seed, args.placement)


def input_files(args: argparse.Namespace, *paths) -> list:
    """The input files of a command: ``paths`` and the robot and instrument files it was given."""
    return [*paths, *(f for f in (args.robot, getattr(args, "instrument", None)) if f)]


def add_robot_args(p: argparse.ArgumentParser) -> None:
    """Options shared by every command that builds a simulated robot."""
    add_robot_file_arg(p, "the simulated robot's nominal geometry")
    p.add_argument(
        "--preset",
        default="paper",
        choices=PRESETS,
        help="robot preset: its errors, on --robot (default: paper, with its reducers' dead band; paper-no-backlash without)",
    )
    p.add_argument(
        "--robot-seed", type=SEED, default=None, help="draw robot N of the preset's kind instead of the embedded one"
    )
    p.add_argument("--seed", type=SEED, default=0, help="servo-noise and tracker-noise seed (default: 0)")
    p.add_argument(
        "--backend",
        default="pymunk",
        choices=BACKENDS,
        help="pymunk: rigid-body simulation (default); analytic: the compliant equilibrium",
    )
    p.add_argument("--no-nongeometric", action="store_true", help="switch every non-geometric error off")


def add_setup_args(p: argparse.ArgumentParser) -> None:
    """``--instrument``, ``--setup-seed`` and ``--placement``: the simulated instrument and its setup."""
    add_instrument_arg(p, "the simulated instrument")
    p.add_argument(
        "--setup-seed",
        type=SEED,
        default=0,
        help="draw the simulated instrument's setup N: an instrument-frame one 1.5-3 m away at any angle, "
        "every point 1-3 mm off its nominal mount (default: 0; the paper's tracker is always exact)",
    )
    p.add_argument(
        "--placement",
        metavar="THETA_DEG,TX_MM,TY_MM",
        default=None,
        help="put the instrument frame here instead (base -> instrument: turned THETA_DEG, the base origin at "
        "(TX_MM, TY_MM) in it)",
    )
