"""Command-line plumbing every command shares: integer options with ranges, usage errors on one
line, and the rule that exactly the project's own errors become a one-line message (exit 2)."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable
from typing import Any

MAX_SEED = 2**63 - 1  # numpy's SeedSequence takes any non-negative int; a wider one is a typo [-]


def plural(n: int, noun: str) -> str:
    """``"3 drawn robots"``, ``"1 drawn robot"``: a count and its noun, for a message."""
    return f"{n} {noun}{'s' if n != 1 else ''}"


def bar_disabled(progress: bool) -> bool | None:
    """tqdm's ``disable=`` for a progress bar asked for with ``progress``: off when not asked for, and
    None (tqdm's own test: off unless stderr is a terminal) when asked for, so that a log redirected
    to a file gets no bar fragments (``train structured: 0step [00:00, ?step/s]``)."""
    return True if not progress else None


def counting_int(minimum: int, maximum: int = MAX_SEED) -> Callable[[str], int]:
    """An argparse ``type``: an integer in [minimum, maximum]; argparse names the option in its error."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if not minimum <= value <= maximum:
            raise argparse.ArgumentTypeError(f"{value} is outside {minimum}..{maximum}")
        return value

    return parse


SEED = counting_int(0)


class OneLineParser(argparse.ArgumentParser):
    """argparse with its usage errors on one line (the usage block is what ``--help`` is for)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def user_errors() -> tuple[type[BaseException], ...]:
    """Errors that are the user's to fix: exactly the :class:`fourrrr.errors.FourrrrError` family
    (a bad file or argument, an unreachable pose, a refused calibration, a move the robot did not
    make, a missing optional package). Anything else is a bug and keeps its traceback."""
    from fourrrr.errors import FourrrrError

    return (FourrrrError,)


def run_reporting_errors(prog: str, fn: Callable[..., Any], *args: Any) -> int:
    """``fn(*args)``; bad input is the user's to fix: one clear line on stderr, exit code 2, no traceback."""
    try:
        return int(fn(*args) or 0)
    except user_errors() as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader left (``fourrrr calibrate ... | head``): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit's flush
        return 1
