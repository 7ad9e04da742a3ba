"""The ``fourrrr`` command line (``fourrrr.cli.parser``; a module per stage of its commands)."""

from fourrrr.cli.parser import TRAINING_COMMANDS, build_parser, main
from fourrrr.console import counting_int, run_reporting_errors, user_errors

__all__ = ["TRAINING_COMMANDS", "build_parser", "counting_int", "main", "run_reporting_errors", "user_errors"]
