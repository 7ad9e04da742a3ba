"""The ``fourrrr`` command line. Each subcommand is one ``add_<name>`` function, in this package's
module of its stage, that registers its parser and a handler; all logic lives in the library modules."""

from __future__ import annotations

import argparse
import sys

from fourrrr.cli.calibrate import add_calibrate
from fourrrr.cli.campaign import add_measure, add_repeatability, add_sensitivity
from fourrrr.cli.compensate import add_compensate
from fourrrr.cli.evaluate import add_evaluate
from fourrrr.console import OneLineParser, run_reporting_errors


def _add_report(sub) -> None:
    from fourrrr.studies import report, report_cli

    p = sub.add_parser(
        "report",
        help="comparison report: the paper's tables and figures, every method, many robots",
        description=report.__doc__.split("\n\n")[0],
    )
    report_cli.add_arguments(p)
    p.set_defaults(handler=report_cli.run)


#: Commands whose options are a config dataclass (console.parse_config): name -> (module, help).
TRAINING_COMMANDS: dict[str, tuple[str, str]] = {
    "train-residual": (
        "fourrrr.studies.train_residual",
        "the main job: measure, calibrate, train the residual MLP, Table V (= training/train_residual.py)",
    ),
    "train-rl": ("fourrrr.rl.train_cli", "RL fine-tuning on top of the residual MLP (= training/train_rl.py)"),
}


def _add_training(sub) -> None:
    for name, (_, help_text) in TRAINING_COMMANDS.items():
        sub.add_parser(name, help=help_text, add_help=False)  # its options: fourrrr NAME --help


#: Each subcommand's ``_add_<name>``, in the order ``fourrrr --help`` lists them.
SUBCOMMANDS = (
    add_calibrate,
    add_compensate,
    add_evaluate,
    add_measure,
    add_repeatability,
    _add_report,
    add_sensitivity,
    _add_training,
)


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="fourrrr",
        description="Calibration testbed for planar n-RRR parallel positioners (default: the paper's 4RRR).",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for add in SUBCOMMANDS:
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] in TRAINING_COMMANDS:
        import importlib

        module = importlib.import_module(TRAINING_COMMANDS[argv[0]][0])
        return int(module.cli(argv[1:], prog=f"fourrrr {argv[0]}"))
    parser = build_parser()
    args = parser.parse_args(argv)
    return run_reporting_errors(f"fourrrr {args.command}", args.handler, args)
