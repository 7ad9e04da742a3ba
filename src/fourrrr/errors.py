"""The project's exception types, in one place.

Every error a user can cause (a bad file, an unreachable pose, a refused calibration, a move the
robot did not make, a bad argument) is a :class:`FourrrrError`, and most are also the built-in
type a caller would expect (``ValueError``, ``RuntimeError``). The command line turns exactly the
:class:`FourrrrError` family into one line on stderr with exit code 2; anything else is a bug and
keeps its traceback (exit 1).
"""

from __future__ import annotations

import copy
import os
from typing import Any

import numpy as np
import numpy.typing as npt


class FourrrrError(Exception):
    """An error the user can fix (bad input, an impossible request); reported in one line."""


class InputError(FourrrrError, ValueError):
    """An argument or value that cannot be used (out of range, wrong shape, not finite, unknown name)."""


class ConvergenceWarning(UserWarning):
    """A fit that stopped before it converged: its result stands, but may be worse than the data allow."""


class MissingDependencyError(FourrrrError, ImportError):
    """An optional package that a requested feature needs is not installed."""


class PathError(FourrrrError, ValueError):
    """A path that cannot be read or written as asked: one line naming it."""


class CSVFormatError(FourrrrError, ValueError):
    """A malformed CSV file. ``row`` is the 1-based data row (None for the header or file),
    ``line`` the 1-based file line, ``column`` the column name (None when not one column)."""

    def __init__(
        self,
        message: str,
        *,
        path: str | os.PathLike | None = None,
        row: int | None = None,
        line: int | None = None,
        column: str | None = None,
    ):
        where = []
        if path is not None:
            where.append(os.fspath(path))
        if row is not None:
            where.append(f"row {row}")
        if line is not None:
            where.append(f"line {line}")
        if column is not None:
            where.append(f"column {column!r}")
        super().__init__(f"{': '.join([', '.join(where), message]) if where else message}")
        self.path, self.row, self.line, self.column = path, row, line, column
        self.message = message


class ModelFileError(FourrrrError, ValueError):
    """A compensator file that cannot be used: corrupt, of another kind or another geometry version."""


class ActorError(FourrrrError, ValueError):
    """Weights or an architecture that do not make a deterministic actor (one line, no file name:
    the caller adds it)."""


class WorkspaceError(FourrrrError, ValueError):
    """A pose (or command) that some chain cannot reach. ``chain`` is 1-based."""

    def __init__(self, message: str, chain: int, index: int | None = None):
        super().__init__(message)
        self.chain = chain
        self.index = index

    def __reduce__(self):  # its own arguments, so it pickles (vector envs send errors between processes)
        return type(self), (str(self), self.chain, self.index)

    def of_rows(self, rows: npt.NDArray[np.int64], targets: npt.NDArray[np.float64]) -> WorkspaceError:
        """The same failure for a call on ``targets[rows]``: the row named is the caller's (1-based in the
        message, 0-based in ``index``). ``targets``: (n, 3) [mm, mm, rad]."""
        if self.index is None:
            return self
        k = int(rows[self.index])
        x, y, phi = targets[k]
        return WorkspaceError(
            f"target row {k + 1} (x {x:.6g} mm, y {y:.6g} mm, phi {np.degrees(phi):.6g}°) is out "
            f"of reach of chain {self.chain}",
            chain=self.chain,
            index=k,
        )


class MoveError(FourrrrError):
    """A move the robot did not carry out; the robot is left exactly as it was before the call.

    Its pose, torques, noise stream and joint history are those before the failed ``move``, so
    its next move gives bit for bit what it would have given had the failed one never been
    asked for. The two kinds: :class:`UnreachableMoveError` (a :class:`fourrrr.WorkspaceError`,
    so a ValueError: a chain cannot reach the command, found before anything moves) and
    :class:`fourrrr.robots.pymunk_robot.SimulationError` (a RuntimeError: the rigid-body simulation did not
    settle or diverged).
    """


class UnreachableMoveError(WorkspaceError, MoveError):
    """A commanded move out of reach of chain ``chain`` (1-based), found before anything moved."""

    @classmethod
    def of(cls, exc: WorkspaceError) -> UnreachableMoveError:
        """The same message, chain and row as the kinematics' ``exc``."""
        return exc if isinstance(exc, cls) else cls(str(exc), chain=exc.chain, index=exc.index)


class SimulationError(MoveError, RuntimeError):
    """The rigid-body simulation did not settle (step budget spent) or diverged (non-finite state,
    or a joint torn apart). A :class:`fourrrr.robots.analytic.MoveError`: the robot is as before the move."""


class CalibrationError(FourrrrError, ValueError):
    """A calibration that must not be trusted: too few poses, measurements the fit refuses, or a
    fit that did not converge. The message is one line."""

    def in_file(self, path: str | os.PathLike, note: str = "") -> CalibrationError:
        """The same error, its message prefixed with the data file it came from (and ``note`` appended)."""
        new = copy.copy(self)
        new.args = (f"{os.fspath(path)}: {self}{'; ' + note if note else ''}",)
        return new


class OutlierError(CalibrationError):
    """Rows of a campaign that disagree with the fit of the others (``screen``: the test)."""

    def __init__(self, message: str, screen: Any = None):  # a calibration.outlier_screen.OutlierScreen
        super().__init__(message)
        self.screen = screen


class JobError(RuntimeError):
    """A study job failed in a worker (its traceback as text: some exceptions do not pickle)."""


class ClusterError(FourrrrError, RuntimeError):
    """A study engine that cannot be used: a Dask scheduler that does not answer, or a worker that
    runs other code than the driver (one line naming the address or the job)."""
