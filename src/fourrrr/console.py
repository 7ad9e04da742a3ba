"""Command-line plumbing every command shares: integer options with ranges, usage errors on one
line, a config dataclass as a command's options (the training scripts' and the accuracy study's),
and the rule that exactly the project's own errors become a one-line message (exit 2)."""

from __future__ import annotations

import argparse
import ast
import dataclasses
import functools
import inspect
import math
import numbers
import os
import re
import sys
import textwrap
import types
import typing
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

from fourrrr.errors import InputError

C = TypeVar("C")

MAX_NUMBER_TEXT = 100  # characters of a number given as text: a longer one is not typed, it is pasted [-]
# seeds a training run takes: torch and SB3 derive generators from seed * 1000 + member, which a 64-bit
# seed overflows (a traceback deep inside torch)
MAX_TRAINING_SEED = 2**32 - 1  # [-]
MAX_SEED = 2**63 - 1  # numpy's SeedSequence takes any non-negative int; a wider one is a typo [-]
# A number as text, in an option or a CSV cell: ASCII decimal, as the project writes them. Python's int()
# and float() also take "1_0", full-width and Arabic-Indic digits, surrounding spaces, "infinity" and
# "nan"; none of them is a number a user typed on purpose
DECIMAL = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
INTEGER = re.compile(r"[+-]?[0-9]+")


def plural(n: int, noun: str) -> str:
    """``"3 drawn robots"``, ``"1 drawn robot"``: a count and its noun, for a message."""
    return f"{n} {noun}{'s' if n != 1 else ''}"


def bar_disabled(progress: bool) -> bool | None:
    """tqdm's ``disable=`` for a progress bar asked for with ``progress``: off when not asked for, and
    None (tqdm's own test: off unless stderr is a terminal) when asked for, so that a log redirected
    to a file gets no bar fragments (``train structured: 0step [00:00, ?step/s]``)."""
    return True if not progress else None


def integer_text(text: str) -> int:
    """An integer written in ASCII digits (:data:`INTEGER`); else argparse's type error."""
    if not INTEGER.fullmatch(text) or len(text) > MAX_NUMBER_TEXT:
        raise argparse.ArgumentTypeError(f"{text[:40]!r} is not an integer (ASCII digits)")
    return int(text)


def decimal_text(text: str) -> float:
    """A finite number written in ASCII decimal (:data:`DECIMAL`); else argparse's type error."""
    if not DECIMAL.fullmatch(text) or len(text) > MAX_NUMBER_TEXT:
        raise argparse.ArgumentTypeError(f"{text[:40]!r} is not a number (ASCII decimal, e.g. 0.5 or 3e-4)")
    value = float(text)
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text[:40]!r} is not a finite number")
    return value


def counting_int(minimum: int, maximum: int = MAX_SEED) -> Callable[[str], int]:
    """An argparse ``type``: an integer in [minimum, maximum]; argparse names the option in its error."""

    def parse(text: str) -> int:
        value = integer_text(text)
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


# --- a frozen config dataclass as a command's options ----------------------------------------------


@dataclass(frozen=True)
class Option:
    """How a config field appears on the command line, as ``typing.Annotated`` metadata:
    ``aliases`` (``("-o",)``) beside its ``--long-name``, or ``hidden`` (not an option at all); ``low``
    and ``high``: the range of a number (or of each number of a tuple) that :func:`check_fields`
    holds it to (default: an integer in 0..MAX_SEED, a finite number >= 0)."""

    aliases: tuple[str, ...] = ()
    hidden: bool = False
    low: float | None = None
    high: float | None = None


def _field_kind(hint: Any) -> tuple[Any, Option, bool, bool]:
    """(the scalar type, the Option, whether None is allowed, whether it is a tuple) of a field's hint."""
    option = Option()
    if typing.get_origin(hint) is typing.Annotated:
        hint, *meta = typing.get_args(hint)
        option = next((m for m in meta if isinstance(m, Option)), option)
    members = typing.get_args(hint)
    optional = typing.get_origin(hint) in (typing.Union, types.UnionType) and type(None) in members
    kind = next(k for k in members if k is not type(None)) if optional else hint
    many = typing.get_origin(kind) is tuple
    return (typing.get_args(kind)[0] if many else kind), option, optional, many


@functools.cache
def _numeric_fields(cls: type) -> tuple[tuple[Any, Any, float, float, bool, bool], ...]:
    """(field, kind, low, high, optional, many) of each number field of the dataclass ``cls`` (its
    type hints are resolved once per class: a config is made often)."""
    hints = typing.get_type_hints(cls, include_extras=True)
    out = []
    for f in dataclasses.fields(cls):
        kind, option, optional, many = _field_kind(hints[f.name])
        if kind in (int, float):
            low = (0 if kind is int else 0.0) if option.low is None else option.low
            high = (MAX_SEED if kind is int else math.inf) if option.high is None else option.high
            out.append((f, kind, low, high, optional, many))
    return tuple(out)


def check_fields(obj: Any) -> None:
    """Refuse a config dataclass whose numbers are out of their fields' ranges (:class:`Option`'s ``low``
    and ``high``; by default an integer in 0..MAX_SEED and a finite number >= 0): InputError naming
    the field and its option. The one check of the config's numbers, for the CLI and the API alike."""
    cls: type = type(obj)
    for f, kind, low, high, optional, many in _numeric_fields(cls):
        value = getattr(obj, f.name)
        if value is None and optional:
            continue
        for v in value if many and isinstance(value, tuple) else (value,):
            number = isinstance(v, numbers.Integral if kind is int else numbers.Real) and not isinstance(v, bool)
            if not number or not (low <= v <= high and (kind is int or math.isfinite(v))):
                what, fmt = ("an integer", "{:,}") if kind is int else ("a finite number", "{:g}")
                span = f"{fmt.format(low)}..{fmt.format(high)}" if high < math.inf else f">= {fmt.format(low)}"
                shown = "a huge integer" if isinstance(v, numbers.Integral) and abs(int(v)) > MAX_SEED else repr(v)
                raise InputError(f"{f.name} (--{f.name.replace('_', '-')}) is {shown}, must be {what} in {span}")


def field_docs(cls: type) -> dict[str, str]:
    """Each field's docstring (the string literal under it, as CleanRL writes its configs), from the
    class and its dataclass bases, by field name."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            body = ast.parse(textwrap.dedent(inspect.getsource(klass))).body[0]
        except (OSError, TypeError):  # no source (a frozen app): the options go without help
            continue
        stmts = body.body if isinstance(body, ast.ClassDef) else []
        for a, b in zip(stmts, stmts[1:], strict=False):
            if (
                isinstance(a, ast.AnnAssign)
                and isinstance(a.target, ast.Name)
                and isinstance(b, ast.Expr)
                and isinstance(b.value, ast.Constant)
                and isinstance(b.value.value, str)
            ):
                docs[a.target.id] = " ".join(b.value.value.split())
    return docs


def _scalar(kind: Any, optional: bool) -> Callable[[str], Any]:
    """An argparse ``type`` for ``kind`` (int, float, str); ``None`` given for an optional field is None."""

    def parse(text: str) -> Any:
        if optional and text == "None":
            return None
        if kind is int:
            return integer_text(text)
        if kind is float:
            return decimal_text(text)
        return kind(text)

    return parse


def add_config_options(parser: argparse.ArgumentParser, cls: type) -> None:
    """One ``--field-name`` option per field of the config dataclass ``cls``, typed by its annotation
    (bool: ``--x`` / ``--no-x``; a tuple: one or more values; a Literal: its choices; ``X | None``:
    also the word None), its docstring and its default as the help."""
    hints = typing.get_type_hints(cls, include_extras=True)
    docs = field_docs(cls)
    for f in dataclasses.fields(cls):
        kind, option, optional, many = _field_kind(hints[f.name])  # many: kind is a tuple's item
        if option.hidden:
            continue
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()  # type: ignore[operator]
        shown = " ".join(map(str, default)) if isinstance(default, tuple) else default
        args = {"dest": f.name, "default": default, "help": f"{docs.get(f.name, '')} (default: {shown})".strip()}
        names = ["--" + f.name.replace("_", "-"), *option.aliases]
        if kind is bool and not many:
            parser.add_argument(*names, action=argparse.BooleanOptionalAction, **args)
        elif many:
            parser.add_argument(*names, nargs="+", type=_scalar(kind, False), metavar=kind.__name__.upper(), **args)
        elif typing.get_origin(kind) is typing.Literal:
            parser.add_argument(*names, choices=typing.get_args(kind), **args)
        else:
            metavar = kind.__name__.upper() + ("|None" if optional else "")
            parser.add_argument(*names, type=_scalar(kind, optional), metavar=metavar, **args)


def parse_config(cls: type[C], argv: list[str] | None, prog: str, description: str) -> C:
    """``cls`` built from the command line ``argv`` (:func:`add_config_options`); a usage error is
    one line and exit code 2 (:class:`OneLineParser`)."""
    parser = OneLineParser(prog=prog, description=description, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_options(parser, cls)
    ns = vars(parser.parse_args(argv))
    try:
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in ns.items()})
    except InputError as exc:  # a value the config's own checks refuse: a usage error too, before any work
        parser.error(str(exc))  # exits 2
        raise


WORKERS_VAR = "FOURRRR_WORKERS"  # the local pools' default process count, where a command is given none
MAX_WORKERS = 1024  # the most processes a local pool opens (--workers, $FOURRRR_WORKERS) [-]


def default_workers() -> int:
    """The processes a local pool opens when its caller names none: ``$FOURRRR_WORKERS`` where it is
    set (a machine shared with other work, or a test runner that already runs a process per core),
    else one per CPU core. A value that ``--workers`` would refuse is refused, naming the variable."""
    raw = os.environ.get(WORKERS_VAR, "").strip()
    if not raw:
        return os.cpu_count() or 1
    try:
        return counting_int(1, MAX_WORKERS)(raw)
    except argparse.ArgumentTypeError as exc:
        raise InputError(
            f"${WORKERS_VAR} is {raw!r}: expected a whole number of processes >= 1 (at most {MAX_WORKERS}), "
            f"or unset ({exc})"
        ) from None
