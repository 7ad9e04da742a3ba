"""The ``fourrrr`` command line. Each subcommand is one ``_add_<name>`` function that
registers its parser and a handler; all logic lives in the library modules."""

from __future__ import annotations

import argparse
import sys
from typing import Callable

from fourrrr.presets import PRESETS

Handler = Callable[[argparse.Namespace], int]


def _add_robot_args(p: argparse.ArgumentParser) -> None:
    """Options shared by every command that builds a simulated robot."""
    p.add_argument("--preset", default="paper", choices=PRESETS, help="robot preset (default: paper)")
    p.add_argument("--robot-seed", type=int, default=None,
                   help="draw robot N of the preset's kind instead of the embedded one")
    p.add_argument("--seed", type=int, default=0, help="servo-noise and tracker-noise seed (default: 0)")
    p.add_argument("--backend", default="pymunk", choices=("pymunk", "analytic"),
                   help="pymunk rigid-body simulation (default) or the analytic equilibrium")
    p.add_argument("--no-nongeometric", action="store_true", help="switch every non-geometric error off")


# --- command sections: each helper edits only its own ----------------------------------
# (measure / repeatability / sensitivity / calibrate / compensate are added below)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="fourrrr", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name, value in sorted(globals().items()):
        if name.startswith("_add_") and name != "_add_robot_args" and callable(value):
            value(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    return int(args.handler(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
