"""The strict table format of the measurement files (SPEC §10): a header of exactly the expected
columns, ASCII decimal cells, no copied row, angles in degrees written and read exactly.

Lengths are written with ``repr`` (shortest round-trip text). Angles are written in degrees as the
shortest text that converts back to the same radian float, and degrees are converted to radians with
correct rounding (exact decimal arithmetic), so a table written and read back is the same bits. What a
row's values mean (a reachable target, a command near its inverse kinematics) is checked by
:mod:`fourrrr.measure.files`.
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
from collections.abc import Sequence
from decimal import Decimal, localcontext

import numpy as np
import numpy.typing as npt

from fourrrr.console import DECIMAL
from fourrrr.errors import CSVFormatError, InputError
from fourrrr.io.files import atomic_write_text, read_input_bytes
from fourrrr.model.description import RobotDescription

FloatArray = npt.NDArray[np.float64]

_ALPHA_COLUMN = re.compile(r"alpha[0-9]+_deg")
_NON_FINITE = re.compile(r"[+-]?(?:inf|infinity|nan)", re.IGNORECASE)
MAX_CSV_BYTES = 2 * 2**30  # a CSV larger than this is not a campaign (10^7 rows are ~1.5 GB) [bytes]


# Degrees <-> radians with correct rounding: x_rad = round(Decimal(text) * pi / 180).
_PI = Decimal("3.14159265358979323846264338327950288419716939937510582097494459")
_DEC_PREC = 60


def _rad_from_deg_text(text: str) -> float:
    with localcontext() as ctx:
        ctx.prec = _DEC_PREC
        return float(Decimal(text.strip()) * _PI / 180)


def _deg_text(x_rad: float) -> str:
    """Shortest decimal text of x_rad in degrees that converts back to exactly x_rad."""
    with localcontext() as ctx:
        ctx.prec = _DEC_PREC
        exact = Decimal(x_rad) * 180 / _PI
    guess = float(exact)
    for cand in (guess, math.nextafter(guess, math.inf), math.nextafter(guess, -math.inf)):
        text = repr(cand)
        if _rad_from_deg_text(text) == x_rad:
            return text
    for digits in range(17, _DEC_PREC):
        text = f"{exact:.{digits}g}"
        if _rad_from_deg_text(text) == x_rad:
            return text
    raise AssertionError(f"no degree text converts back to {x_rad!r}")  # pragma: no cover


def _check_values(columns: Sequence[str], values: FloatArray, what: str) -> None:
    bad = ~np.isfinite(values)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise InputError(
            f"{what}: row {i + 1}, column {columns[j]!r} is {values[i, j]}, must be finite; nothing written"
        )


def _check_duplicates(
    table: FloatArray, columns: Sequence[str], *, path=None, lines: Sequence[int] | None = None, writing: bool = False
) -> None:
    """Refuse a repeated row. A measurement table (with the tracker points) may measure a target
    several times, each row with its own readings; only a row equal to another in *every* column is
    refused, a copy (a repeated move never reads bit-identical tracker points). A targets or
    commands table, which has no measured values, refuses a repeated target."""
    measured = len(columns) > 3 and not _ALPHA_COLUMN.fullmatch(columns[-1])  # point columns after the angles
    keys = table if measured else table[:, :3]
    seen: dict[tuple[float, ...], int] = {}
    for i, row in enumerate(keys):
        key = tuple(float(v) + 0.0 for v in row)  # +0.0: -0.0 == 0.0
        if key not in seen:
            seen[key] = i
            continue
        j = seen[key]
        where = "" if lines is None else f" (line {lines[j]})"
        if measured:
            msg = (
                f"duplicates row {j + 1}{where} in every column, measured points included: a copy of that row, "
                f"not a repeated measurement (a repeat never reads bit-identical tracker points); delete one"
            )
            column = None
        else:
            msg = (
                f"target pose (x, y, phi) = ({float(row[0])!r} mm, {float(row[1])!r} mm, "
                f"{math.degrees(row[2])!r} deg) duplicates row {j + 1}{where}"
            )
            column = "x_mm,y_mm,phi_deg"
        if writing:
            raise InputError(f"row {i + 1}: {msg}; nothing written")
        raise CSVFormatError(msg, path=path, row=i + 1, line=None if lines is None else lines[i], column=column)


def _format_table(columns: Sequence[str], values: FloatArray) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    deg = [c.endswith("_deg") for c in columns]
    for row in values:
        w.writerow([_deg_text(float(v)) if d else repr(float(v)) for v, d in zip(row, deg, strict=False)])
    return buf.getvalue()


def write_table(path, columns: Sequence[str], values: FloatArray, what: str) -> None:
    _check_values(columns, values, what)
    _check_duplicates(values, columns, writing=True)
    atomic_write_text(path, _format_table(columns, values))


def parse_table(
    path: str | os.PathLike,
    columns: Sequence[str],
    min_rows: int,
    robot: RobotDescription,
    optional: Sequence[str] = (),
) -> tuple[FloatArray, list[int], tuple[str, ...]]:
    """Parse a CSV with exactly ``columns`` (or ``columns`` then ``optional``); angles (``*_deg``) come
    back in rad. Returns the table (n, len(columns)) (or with the optional ones), each row's file line
    and the columns the file had. A header of another joint count names ``robot``; a copied row is refused; what a row's values
    mean is the caller's to check."""
    data = read_input_bytes(path, "CSV file", MAX_CSV_BYTES, error=CSVFormatError)
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise CSVFormatError(f"not UTF-8 text ({exc.reason} at byte {exc.start})", path=path) from None
    if "\x00" in text:
        raise CSVFormatError(f"not a text file (NUL byte at character {text.index(chr(0))})", path=path)
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = next(reader)
    except StopIteration:
        raise CSVFormatError(f"empty file, expected the header {','.join(columns)}", path=path, line=1) from None
    except csv.Error as exc:
        raise CSVFormatError(f"unreadable header: {exc}", path=path, line=1) from None
    if optional and header == [*columns, *optional]:
        columns = (*columns, *optional)
    expected = list(columns)
    spaced = next((j for j, h in enumerate(header) if h != h.strip()), None)
    if spaced is not None:  # "exactly" (docs/file-formats.md): a name with spaces is another name
        raise CSVFormatError(
            f"header column {spaced + 1} is {header[spaced]!r} (spaces around the name); expected exactly "
            f"{','.join(expected)}",
            path=path,
            line=1,
            column=header[spaced].strip(),
        )
    angles = [h for h in header if _ALPHA_COLUMN.fullmatch(h)]
    angles_expected = [c for c in expected if _ALPHA_COLUMN.fullmatch(c)]
    if angles and angles_expected and len(angles) != len(angles_expected):  # a file of another robot
        col = next((c for c in [*angles_expected, *angles] if (c in angles) != (c in angles_expected)), None)
        raise CSVFormatError(
            f"the header has {len(angles)} joint-angle columns, the robot {robot.name!r} has "
            f"{len(angles_expected)} chains; expected exactly {','.join(expected)}",
            path=path,
            line=1,
            column=col,
        )
    if header != expected:
        missing = [c for c in expected if c not in header]
        extra = [h for h in header if h not in expected]
        if missing and extra and len(header) == len(expected):
            j = next(k for k, (h, e) in enumerate(zip(header, expected, strict=False)) if h != e)
            msg = f"header column {j + 1} is {header[j]!r}, expected {expected[j]!r}"
            col = expected[j]
        elif missing:
            msg = f"header lacks column(s) {', '.join(map(repr, missing))}"
            col = missing[0]
        elif extra:
            msg = f"header has unexpected column(s) {', '.join(map(repr, extra))}"
            col = extra[0]
        elif len(set(header)) != len(header):
            dup = next(h for h in header if header.count(h) > 1)
            msg, col = f"header repeats column {dup!r}", dup
        else:
            j = next(k for k, (h, e) in enumerate(zip(header, expected, strict=False)) if h != e)
            msg, col = (
                f"header column {j + 1} is {header[j]!r}, expected {expected[j]!r} (columns out of order)",
                expected[j],
            )
        also = f" (optionally followed by {','.join(optional)})" if optional else ""
        raise CSVFormatError(f"{msg}; expected exactly {','.join(expected)}{also}", path=path, line=1, column=col)
    deg = [c.endswith("_deg") for c in columns]
    rows: list[list[float]] = []
    lines: list[int] = []
    try:
        for fields in reader:
            line = reader.line_num
            if not fields or (len(fields) == 1 and not fields[0].strip()):
                continue  # a blank line
            row_no = len(rows) + 1
            if len(fields) != len(columns):
                raise CSVFormatError(
                    f"{len(fields)} fields, expected {len(columns)} ({','.join(columns)})",
                    path=path,
                    row=row_no,
                    line=line,
                )
            values = []
            for text_cell, name, is_deg in zip(fields, columns, deg, strict=False):
                cell = text_cell.strip()
                if not cell:
                    raise CSVFormatError("empty cell", path=path, row=row_no, line=line, column=name)
                if _NON_FINITE.fullmatch(cell):
                    raise CSVFormatError(
                        f"{cell!r} is not a finite number", path=path, row=row_no, line=line, column=name
                    )
                if not DECIMAL.fullmatch(cell):
                    raise CSVFormatError(
                        f"{cell!r} is not a number (ASCII decimal, e.g. -60.039 or 1.5e-3)",
                        path=path,
                        row=row_no,
                        line=line,
                        column=name,
                    )
                v = float(cell)
                if not math.isfinite(v):  # 1e999: a number past a float's range
                    raise CSVFormatError(
                        f"{cell!r} is not a finite number", path=path, row=row_no, line=line, column=name
                    )
                values.append(_rad_from_deg_text(cell) if is_deg else v)
            rows.append(values)
            lines.append(line)
    except csv.Error as exc:
        raise CSVFormatError(f"malformed CSV: {exc}", path=path, line=reader.line_num) from None
    if len(rows) < min_rows:
        raise CSVFormatError(f"{len(rows)} data rows, need at least {min_rows}", path=path)
    table = np.array(rows, dtype=np.float64).reshape(len(rows), len(columns))
    _check_duplicates(table, columns, path=path, lines=lines)
    return table, lines, tuple(columns)
