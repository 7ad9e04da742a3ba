"""TOML text and its numbers as the description files read them (robot files, SPEC §11; instrument
files, SPEC §12): :func:`load_toml` and :func:`toml_number`, every refusal one line naming the key;
and :func:`toml_string`, a name as the files write it back."""

from __future__ import annotations

import math
import sys
from typing import Any

from fourrrr.errors import InputError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib


def load_toml(text: str, source: str) -> dict[str, Any]:
    """The table of TOML ``text``; not TOML, or a number Python will not convert (an integer of more
    than 4,300 digits), is one line naming ``source``."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{source}: not valid TOML: {exc}") from None
    except ValueError as exc:  # an integer of more digits than Python converts to int
        # Python's own words, less its advice to a programmer ("use sys.set_int_max_str_digits()")
        raise InputError(f"{source}: unreadable number: {str(exc).split(';')[0]}") from None


def toml_number(value: Any, where: str) -> float:
    """A finite number (a TOML integer or float, not a boolean) as a float; ``where`` names the key."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"{where}: expected a number, got {value!r}")
    try:
        v = float(value)
    except OverflowError:  # an integer past a float's range
        raise InputError(f"{where}: must be finite, got an integer of {len(str(abs(value)))} digits") from None
    if not math.isfinite(v):
        raise InputError(f"{where}: must be finite, got {value!r}")
    return v


def toml_string(text: str) -> str:
    """``text`` as a TOML basic string that reads back as ``text``: quotes, backslashes and the
    control characters TOML forbids there (U+0000..U+001F, U+007F) escaped."""
    out = []
    for ch in text:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'
