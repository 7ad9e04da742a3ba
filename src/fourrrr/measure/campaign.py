"""Measurement: the laser tracker, measurement plans, campaigns and the CSV files (SPEC §6, §10).

Units: every name at a boundary carries its unit (``x_mm``, ``phi_deg``); inside, lengths
are mm and angles rad. Poses are arrays of shape (n, 3) [mm, mm, rad].

The tracker measures two points per pose (the paper's Step 3): the platform centre O1'
and a point O2' on the platform X' axis ``offset_mm`` from the centre; the pose follows
by Eq. 12 (x, y from O1', phi the direction of O2' - O1', computed with ``atan2``: the
paper's ``sgn(dy) acos|dx/r|`` is the same for |phi| < 90°).

CSV files (SPEC §10) are written atomically (a temporary file in the same folder, then
``os.replace``) and read strictly: a malformed file raises :class:`CSVFormatError`
naming the data row (1-based), the file line and the column at fault. Lengths are
written with ``repr`` (shortest round-trip text). Angles are written in degrees as the
shortest text that converts back to the same radian float, and degrees are converted to
radians with correct rounding (exact decimal arithmetic), so ``read_csv(write_csv(m))``
reproduces every array bit for bit.
"""

from __future__ import annotations

import csv
import io
import math
import os
import sys
from dataclasses import dataclass
from decimal import Decimal, localcontext
from typing import Sequence

import numpy as np
import numpy.typing as npt
from tqdm import tqdm

from fourrrr.model.geometry import N_CHAINS, Geometry
from fourrrr.io.files import atomic_write_text, read_input_bytes
from fourrrr.model.kinematics import WorkspaceError, as_batch, inverse
from fourrrr.errors import CSVFormatError, InputError

FloatArray = npt.NDArray[np.float64]

# --- the laser tracker ----------------------------------------------------------------------

#: Leica AT901-B repeatability per axis (paper, Fig. 10) [mm].
TRACKER_SIGMA_X_MM = 1.048e-3
TRACKER_SIGMA_Y_MM = 1.071e-3
#: Distance of the second measured point O2' from the platform centre along X' [mm].
TRACKER_OFFSET_MM = 100.0


def _wrap(a: FloatArray) -> FloatArray:
    return (a + np.pi) % (2 * np.pi) - np.pi


class LaserTracker:
    """A laser tracker measuring two points on the moving platform (SPEC §6).

    sigma_x_mm, sigma_y_mm: Gaussian noise per axis on every measured point [mm] (0 for
    an ideal instrument). offset_mm: distance of O2' from the centre on the X' axis [mm].
    seed: the noise stream (anything ``numpy.random.default_rng`` accepts); the same seed
    gives the same numbers for the same sequence of calls.
    """

    def __init__(self, sigma_x_mm: float = TRACKER_SIGMA_X_MM, sigma_y_mm: float = TRACKER_SIGMA_Y_MM,
                 offset_mm: float = TRACKER_OFFSET_MM, seed: int | Sequence[int] | np.random.SeedSequence | None = 0):
        for name, v in (("sigma_x_mm", sigma_x_mm), ("sigma_y_mm", sigma_y_mm)):
            if not (np.isfinite(v) and v >= 0):
                raise InputError(f"{name} must be finite and >= 0, got {v}")
        if not (np.isfinite(offset_mm) and offset_mm > 0):
            raise InputError(f"offset_mm must be finite and > 0, got {offset_mm}")
        self.sigma_x_mm = float(sigma_x_mm)
        self.sigma_y_mm = float(sigma_y_mm)
        self.offset_mm = float(offset_mm)
        self.reseed(seed)

    @classmethod
    def ideal(cls, offset_mm: float = TRACKER_OFFSET_MM) -> "LaserTracker":
        """A noise-free tracker."""
        return cls(0.0, 0.0, offset_mm)

    def reseed(self, seed: int | Sequence[int] | np.random.SeedSequence | None) -> None:
        """Restart the noise stream."""
        self._rng = np.random.default_rng(seed)

    @property
    def sigma_phi_rad(self) -> float:
        """Standard deviation of the Eq. 12 orientation at phi = 0 [rad] (small-noise limit)."""
        return math.sqrt(2.0) * self.sigma_y_mm / self.offset_mm

    def true_points(self, poses: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Noise-free O1', O2' for poses (3,) or (n, 3) [mm, mm, rad]; each (2,) or (n, 2) [mm]."""
        p, single = as_batch(poses, 3, "poses")
        m1 = p[:, :2].copy()
        m2 = m1 + self.offset_mm * np.stack([np.cos(p[:, 2]), np.sin(p[:, 2])], axis=1)
        return (m1[0], m2[0]) if single else (m1, m2)

    def measure(self, poses: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Measured O1', O2' for poses (3,) or (n, 3) [mm, mm, rad]; each (2,) or (n, 2) [mm].

        Noise is drawn as one (n, 2, 2) block [pose, point (O1', O2'), axis (x, y)].
        """
        p, single = as_batch(poses, 3, "poses")
        m1, m2 = self.true_points(p)
        noise = self._rng.standard_normal((p.shape[0], 2, 2)) * np.array([self.sigma_x_mm, self.sigma_y_mm])
        m1, m2 = m1 + noise[:, 0], m2 + noise[:, 1]
        return (m1[0], m2[0]) if single else (m1, m2)

    @staticmethod
    def pose_from_points(m1: npt.ArrayLike, m2: npt.ArrayLike) -> FloatArray:
        """Eq. 12: pose (3,) or (n, 3) [mm, mm, rad] from O1', O2' of shape (2,) or (n, 2) [mm]."""
        return pose_from_points(m1, m2)


def pose_from_points(m1: npt.ArrayLike, m2: npt.ArrayLike) -> FloatArray:
    """Eq. 12: pose (3,) or (n, 3) [mm, mm, rad] from O1', O2' of shape (2,) or (n, 2) [mm].

    x, y = O1'; phi = atan2 of O2' - O1' (in (-pi, pi]).
    """
    a, single = as_batch(m1, 2, "m1")
    b, single_b = as_batch(m2, 2, "m2")
    if a.shape != b.shape:
        raise InputError(f"m1 and m2 differ in shape: {np.shape(m1)} vs {np.shape(m2)}")
    d = b - a
    if np.any((d[:, 0] == 0) & (d[:, 1] == 0)):
        i = int(np.flatnonzero((d[:, 0] == 0) & (d[:, 1] == 0))[0])
        raise InputError(f"row {i}: O1' and O2' coincide, the orientation is undefined")
    pose = np.column_stack([a, np.arctan2(d[:, 1], d[:, 0])])
    return pose[0] if single and single_b else pose


# --- plans ---------------------------------------------------------------------------------

def _readonly(a: FloatArray) -> FloatArray:
    a.setflags(write=False)
    return a


def _grid_axis(n_side: int, half_width_mm: float) -> FloatArray:
    if int(n_side) != n_side or n_side < 2:
        raise InputError(f"n_side must be an integer >= 2, got {n_side}")
    if not (np.isfinite(half_width_mm) and half_width_mm > 0):
        raise InputError(f"half_width_mm must be finite and > 0, got {half_width_mm}")
    n = int(n_side)
    spacing = 2.0 * half_width_mm / (n - 1)
    return (np.arange(n) - (n - 1) / 2.0) * spacing  # exactly symmetric, exact zero for odd n


def grid_plan(n_side: int = 7, half_width_mm: float = 60.0, phi_rad: float = 0.0,
              include_origin: bool = False) -> FloatArray:
    """A square grid of poses, shape (k, 3) [mm, mm, rad].

    ``n_side`` points per side over [-half_width_mm, half_width_mm]², all at orientation
    ``phi_rad``. Order: row-major with y in the outer loop (y ascending, then x ascending).
    ``include_origin=False`` drops the pose (0, 0) (home), present for odd ``n_side``.
    """
    axis = _grid_axis(n_side, half_width_mm)
    yy, xx = np.meshgrid(axis, axis, indexing="ij")
    pts = np.column_stack([xx.ravel(), yy.ravel(), np.full(xx.size, float(phi_rad))])
    if not include_origin:
        pts = pts[~((pts[:, 0] == 0.0) & (pts[:, 1] == 0.0))]
    return pts


def dense_grid(n: int = 25, half_width_mm: float = 60.0, phi_rad: float = 0.0) -> FloatArray:
    """Dense grid for error maps (origin included), shape (n², 3) [mm, mm, rad], order as :func:`grid_plan`."""
    return grid_plan(n, half_width_mm, phi_rad, include_origin=True)


def varied_phi_plan(n_side: int = 7, half_width_mm: float = 60.0, phi_amp_deg: float = 2.0,
                    include_origin: bool = False) -> FloatArray:
    """The :func:`grid_plan` grid with orientation varied, shape (k, 3) [mm, mm, rad].

    phi = +phi_amp_deg on the grid's "black" squares ((ix + iy) even, ix, iy the grid
    indices from the -x, -y corner) and -phi_amp_deg on the "white" ones: a checkerboard.
    With phi varied the 28 parameters become identifiable (SPEC §8).
    """
    base = grid_plan(n_side, half_width_mm, 0.0, include_origin=True)
    axis = _grid_axis(n_side, half_width_mm)
    spacing = axis[1] - axis[0]
    ix = np.rint((base[:, 0] - axis[0]) / spacing).astype(int)
    iy = np.rint((base[:, 1] - axis[0]) / spacing).astype(int)
    amp = math.radians(phi_amp_deg)
    base[:, 2] = np.where((ix + iy) % 2 == 0, amp, -amp)
    if not include_origin:
        base = base[~((base[:, 0] == 0.0) & (base[:, 1] == 0.0))]
    return base


#: The paper's calibration plan (Step 1): 7 × 7 grid at 20 mm over [-60, 60]² mm without
#: the origin, phi = 0; shape (48, 3) [mm, mm, rad], row-major, y outer loop.
CALIBRATION_PLAN: FloatArray = _readonly(grid_plan(7, 60.0))

#: Names of the held-out test points (SPEC §6).
TEST_POINT_NAMES: tuple[str, ...] = tuple(f"P{k}" for k in range(1, 9))
#: Held-out test points P1..P8 (SPEC §6), shape (8, 3) [mm, mm, rad].
TEST_POINTS: FloatArray = _readonly(np.array([
    [30.0, 0.0, 0.0], [0.0, 30.0, 0.0], [30.0, 30.0, 0.0], [-30.0, 0.0, 0.0],
    [-30.0, 30.0, 0.0], [0.0, -30.0, 0.0], [-30.0, -30.0, 0.0], [30.0, -30.0, 0.0],
]))

OPTIMAL_PHI_DEG = (-2.0, 0.0, 2.0)  # orientations offered to the pose selection [deg]
OPTIMAL_GRID_SIDE = 13  # candidate grid per orientation over the 120 mm square (10 mm spacing)


def optimal_plan(budget: int = 48, n_side: int = OPTIMAL_GRID_SIDE, half_width_mm: float = 60.0,
                 phi_deg: Sequence[float] = OPTIMAL_PHI_DEG) -> FloatArray:
    """Greedy D-optimal plan (``calibration.select_poses``) of ``budget`` poses from a grid of
    candidates with phi varied; the same measurement budget as the paper's, full rank."""
    from fourrrr.calibration.identification import select_poses

    axis = _grid_axis(n_side, half_width_mm)
    cand = np.array([[x, y, np.radians(p)] for p in phi_deg for y in axis for x in axis])
    return select_poses(cand, budget)


#: Named calibration plans, 48 poses each ("optimal48" is computed on first use).
PLANS: dict[str, FloatArray | None] = {
    "paper48": CALIBRATION_PLAN,
    "varied-phi": _readonly(varied_phi_plan()),
    "optimal48": None,
}


def plan(name: str) -> FloatArray:
    """A named plan from :data:`PLANS`, shape (k, 3) [mm, mm, rad] (a copy)."""
    if name not in PLANS:
        raise InputError(f"unknown plan {name!r}; known: {', '.join(PLANS)}")
    if PLANS[name] is None:
        PLANS[name] = _readonly(optimal_plan(48))
    return PLANS[name].copy()


# --- measurements ----------------------------------------------------------------------------

@dataclass(frozen=True)
class Measurements:
    """One measurement campaign (or a lab's CSV).

    targets: (n, 3) [mm, mm, rad], target poses. alpha_cmd: (n, 4) [rad], the encoder
    angles commanded there. m1, m2: (n, 2) [mm], measured O1' and O2'. true_poses:
    (n, 3) [mm, mm, rad], where the simulated robot really was (None for measured data).
    """

    targets: FloatArray
    alpha_cmd: FloatArray
    m1: FloatArray
    m2: FloatArray
    true_poses: FloatArray | None = None

    def __post_init__(self) -> None:
        targets, _ = as_batch(self.targets, 3, "targets")
        n = targets.shape[0]
        fields: dict[str, FloatArray] = {"targets": targets}
        for name, width in (("alpha_cmd", N_CHAINS), ("m1", 2), ("m2", 2)):
            a, _ = as_batch(getattr(self, name), width, name)
            if a.shape[0] != n:
                raise InputError(f"{name}: {a.shape[0]} rows, targets has {n}")
            fields[name] = a
        if self.true_poses is not None:
            t, _ = as_batch(self.true_poses, 3, "true_poses")
            if t.shape[0] != n:
                raise InputError(f"true_poses: {t.shape[0]} rows, targets has {n}")
            fields["true_poses"] = t
        for name, a in fields.items():
            a = np.array(a, dtype=np.float64, copy=True)
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    def __len__(self) -> int:
        return int(self.targets.shape[0])

    @property
    def measured_poses(self) -> FloatArray:
        """Poses by Eq. 12 from m1, m2, shape (n, 3) [mm, mm, rad]."""
        return pose_from_points(self.m1, self.m2)

    @property
    def errors(self) -> FloatArray:
        """Measured minus target: (δx [mm], δy [mm], δφ [rad]), shape (n, 3); δφ wrapped to (-π, π]."""
        e = self.measured_poses - self.targets
        e[:, 2] = _wrap(e[:, 2])
        return e

    def subset(self, index: npt.ArrayLike) -> "Measurements":
        """The rows ``index`` (an index array or boolean mask)."""
        idx = np.asarray(index)
        return Measurements(self.targets[idx], self.alpha_cmd[idx], self.m1[idx], self.m2[idx],
                            None if self.true_poses is None else self.true_poses[idx])

    def summary(self) -> dict[str, float]:
        """Error figures: ``n``, ``dx_min_mm``, ``dx_max_mm``, ``dy_min_mm``, ``dy_max_mm``, ``max_abs_dphi_deg``."""
        e = self.errors
        return {
            "n": len(self),
            "dx_min_mm": float(e[:, 0].min()), "dx_max_mm": float(e[:, 0].max()),
            "dy_min_mm": float(e[:, 1].min()), "dy_max_mm": float(e[:, 1].max()),
            "max_abs_dphi_deg": float(np.degrees(np.abs(e[:, 2]).max())),
        }

    def summary_line(self) -> str:
        """One line: pose count, δx/δy ranges [mm], max |δφ| [deg]."""
        s = self.summary()
        return (f"{s['n']} poses: dx {s['dx_min_mm']:+.4f} .. {s['dx_max_mm']:+.4f} mm "
                f"(range {s['dx_max_mm'] - s['dx_min_mm']:.4f}), dy {s['dy_min_mm']:+.4f} .. "
                f"{s['dy_max_mm']:+.4f} mm (range {s['dy_max_mm'] - s['dy_min_mm']:.4f}), "
                f"max |dphi| {s['max_abs_dphi_deg']:.4f} deg")


def run_campaign(robot, tracker: LaserTracker, targets: npt.ArrayLike, commands: npt.ArrayLike | None = None, *,
                 model_geometry: Geometry | None = None, return_home: bool = True, mode: int = 1,
                 progress: bool = True) -> Measurements:
    """Measure ``robot`` at ``targets`` (n, 3) [mm, mm, rad] with ``tracker``.

    The controller only knows a model of the robot: by default it commands the inverse
    kinematics of ``model_geometry`` (default the nominal geometry, never the robot's true
    one); ``commands`` (n, 4) [rad] overrides that (e.g. compensated commands). With
    ``return_home`` (default, the paper's Steps 2–3) the robot goes to the model's home
    command before every measured pose, so every pose is approached the same way (this
    matters with joint clearance); the home moves are not measured. A tqdm progress bar
    goes to stderr unless ``progress=False``.
    """
    t, _ = as_batch(targets, 3, "targets")
    model = Geometry.nominal() if model_geometry is None else model_geometry
    if commands is None:
        cmds = np.atleast_2d(inverse(model, t, mode=mode))
    else:
        cmds, _ = as_batch(commands, N_CHAINS, "commands")
        if cmds.shape[0] != t.shape[0]:
            raise InputError(f"commands: {cmds.shape[0]} rows, targets has {t.shape[0]}")
    home = inverse(model, np.zeros(3), mode=mode)
    n = t.shape[0]
    true_poses = np.empty((n, 3))
    m1 = np.empty((n, 2))
    m2 = np.empty((n, 2))
    for j in tqdm(range(n), desc="measure", unit="pose", file=sys.stderr, disable=not progress, leave=False):
        if return_home:
            robot.move(home)
        pose = np.asarray(robot.move(cmds[j]), dtype=np.float64)
        true_poses[j] = pose
        m1[j], m2[j] = tracker.measure(pose)
    return Measurements(t, cmds, m1, m2, true_poses)


# --- CSV files -------------------------------------------------------------------------------

TARGET_COLUMNS: tuple[str, ...] = ("x_mm", "y_mm", "phi_deg")
ALPHA_COLUMNS: tuple[str, ...] = tuple(f"alpha{n}_deg" for n in range(1, N_CHAINS + 1))
COMMAND_COLUMNS: tuple[str, ...] = TARGET_COLUMNS + ALPHA_COLUMNS
POINT_COLUMNS: tuple[str, ...] = ("m1x_mm", "m1y_mm", "m2x_mm", "m2y_mm")
#: The measurement CSV header (SPEC §10), in order.
MEASUREMENT_COLUMNS: tuple[str, ...] = COMMAND_COLUMNS + POINT_COLUMNS
MAX_CSV_BYTES = 2 * 2**30  # a CSV larger than this is not a campaign (10^7 rows are ~1.5 GB) [bytes]
# Plausibility of a row: what no measurement of this robot can be. The robot's errors are below
# 0.5 mm and 0.3° (SPEC §5, Table V "before"), so these bounds are far outside anything real and
# only catch columns that are not of one pose (swapped, wrong unit, another robot, a typo).
MAX_COMMAND_DEVIATION_DEG = 5.0  # commanded alpha_n vs the nominal inverse kinematics of the row's target [deg]
MAX_MEASURED_DEVIATION_MM = 25.0  # measured platform centre O1' vs the row's target [mm]
MAX_MEASURED_DEVIATION_DEG = 5.0  # measured orientation (O2' - O1') vs the row's target phi [deg]
MIN_POINT_SEPARATION_MM = 1.0  # O1'-O2' closer than this: tracker noise swamps the orientation [mm]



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
        raise InputError(f"{what}: row {i + 1}, column {columns[j]!r} is {values[i, j]}, must be finite; nothing written")


def _check_duplicates(targets: FloatArray, *, path=None, lines: Sequence[int] | None = None, writing: bool = False) -> None:
    seen: dict[tuple[float, float, float], int] = {}
    for i, row in enumerate(targets):
        key = (float(row[0]) + 0.0, float(row[1]) + 0.0, float(row[2]) + 0.0)  # +0.0: -0.0 == 0.0
        if key in seen:
            msg = (f"target pose (x, y, phi) = ({float(row[0])!r} mm, {float(row[1])!r} mm, "
                   f"{math.degrees(row[2])!r} deg) duplicates row {seen[key] + 1}")
            if writing:
                raise InputError(f"row {i + 1}: {msg}; nothing written")
            raise CSVFormatError(msg, path=path, row=i + 1, line=None if lines is None else lines[i],
                                 column="x_mm,y_mm,phi_deg")
        seen[key] = i


def _format_table(columns: Sequence[str], values: FloatArray) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    deg = [c.endswith("_deg") for c in columns]
    for row in values:
        w.writerow([_deg_text(float(v)) if d else repr(float(v)) for v, d in zip(row, deg)])
    return buf.getvalue()


def _write_table(path, columns: Sequence[str], values: FloatArray, what: str) -> None:
    _check_values(columns, values, what)
    _check_duplicates(values[:, :3], writing=True)
    atomic_write_text(path, _format_table(columns, values))


def _read_table(path: str | os.PathLike, columns: Sequence[str], min_rows: int) -> FloatArray:
    """Parse a CSV with exactly ``columns``; angles (``*_deg``) come back in rad. Shape (n, len(columns)).
    Every row is checked for plausibility (:func:`_check_rows`)."""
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
    header = [h.strip() for h in header]
    expected = list(columns)
    if header != expected:
        missing = [c for c in expected if c not in header]
        extra = [h for h in header if h not in expected]
        if missing and extra and len(header) == len(expected):
            j = next(k for k, (h, e) in enumerate(zip(header, expected)) if h != e)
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
            j = next(k for k, (h, e) in enumerate(zip(header, expected)) if h != e)
            msg, col = f"header column {j + 1} is {header[j]!r}, expected {expected[j]!r} (columns out of order)", expected[j]
        raise CSVFormatError(f"{msg}; expected exactly {','.join(expected)}", path=path, line=1, column=col)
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
                raise CSVFormatError(f"{len(fields)} fields, expected {len(columns)} ({','.join(columns)})",
                                     path=path, row=row_no, line=line)
            values = []
            for text_cell, name, is_deg in zip(fields, columns, deg):
                cell = text_cell.strip()
                if not cell:
                    raise CSVFormatError("empty cell", path=path, row=row_no, line=line, column=name)
                try:
                    v = float(cell)
                except ValueError:
                    raise CSVFormatError(f"{cell!r} is not a number", path=path, row=row_no, line=line,
                                         column=name) from None
                if not math.isfinite(v):
                    raise CSVFormatError(f"{cell!r} is not a finite number", path=path, row=row_no, line=line,
                                         column=name)
                values.append(_rad_from_deg_text(cell) if is_deg else v)
            rows.append(values)
            lines.append(line)
    except csv.Error as exc:
        raise CSVFormatError(f"malformed CSV: {exc}", path=path, line=reader.line_num) from None
    if len(rows) < min_rows:
        raise CSVFormatError(f"{len(rows)} data rows, need at least {min_rows}", path=path)
    table = np.array(rows, dtype=np.float64).reshape(len(rows), len(columns))
    _check_duplicates(table[:, :3], path=path, lines=lines)
    _check_rows(table, columns, path, lines)
    return table


def _check_rows(table: FloatArray, columns: Sequence[str], path: str | os.PathLike, lines: Sequence[int]) -> None:
    """Refuse the first row (1-based, with its file line) that no pose of this robot can give:
    a target out of the robot's reach (or |phi| > 180°), a command far from the target's inverse kinematics,
    measured points far from the target or too close together to give an orientation."""

    def fail(i: int, column: str, message: str) -> None:
        raise CSVFormatError(message, path=path, row=i + 1, line=lines[i], column=column)

    targets = table[:, :3]
    turned = np.flatnonzero(np.abs(targets[:, 2]) > math.pi)
    if turned.size:
        i = int(turned[0])
        fail(i, "phi_deg", f"phi_deg = {math.degrees(targets[i, 2]):g} is outside -180 .. 180")
    try:
        nominal = inverse(Geometry.nominal(), targets)
    except WorkspaceError as exc:
        assert exc.index is not None
        fail(exc.index, "x_mm,y_mm,phi_deg", f"the target is out of reach of chain {exc.chain} of the robot")
    if len(columns) > 3 and columns[3] == ALPHA_COLUMNS[0]:
        dev = np.degrees(np.abs(_wrap(table[:, 3:3 + N_CHAINS] - nominal)))
        bad = np.argwhere(dev > MAX_COMMAND_DEVIATION_DEG)
        if bad.size:
            i, n = (int(v) for v in bad[0])
            fail(i, ALPHA_COLUMNS[n], f"{ALPHA_COLUMNS[n]} = {math.degrees(table[i, 3 + n]):g} is "
                 f"{dev[i, n]:.3g}° from the nominal inverse kinematics of the row's target "
                 f"({math.degrees(nominal[i, n]):.6g}°); more than {MAX_COMMAND_DEVIATION_DEG:g}° means the "
                 f"columns are not of one pose")
    if tuple(columns[-4:]) == POINT_COLUMNS:
        m1, m2 = table[:, -4:-2], table[:, -2:]
        off = m1 - targets[:, :2]
        far = np.flatnonzero(np.hypot(off[:, 0], off[:, 1]) > MAX_MEASURED_DEVIATION_MM)
        if far.size:
            i = int(far[0])
            col = "m1x_mm" if abs(off[i, 0]) >= abs(off[i, 1]) else "m1y_mm"
            fail(i, col, f"the measured centre ({m1[i, 0]:g}, {m1[i, 1]:g}) mm is "
                 f"{math.hypot(*off[i]):.4g} mm from the target, more than {MAX_MEASURED_DEVIATION_MM:g} mm")
        d = m2 - m1
        sep = np.hypot(d[:, 0], d[:, 1])
        close = np.flatnonzero(sep < MIN_POINT_SEPARATION_MM)
        if close.size:
            i = int(close[0])
            fail(i, "m2x_mm", f"O2' is {sep[i]:.3g} mm from O1', less than {MIN_POINT_SEPARATION_MM:g} mm: "
                 f"no orientation can be measured")
        dphi = np.degrees(np.abs(_wrap(np.arctan2(d[:, 1], d[:, 0]) - table[:, 2])))
        turned = np.flatnonzero(dphi > MAX_MEASURED_DEVIATION_DEG)
        if turned.size:
            i = int(turned[0])
            fail(i, "m2x_mm", f"the measured orientation is {dphi[i]:.3g}° from the target's phi, more than "
                 f"{MAX_MEASURED_DEVIATION_DEG:g}° (O2' must lie on the platform's X' axis)")


def write_csv(path: str | os.PathLike, measurements: Measurements) -> None:
    """Write a measurement CSV (SPEC §10 header) atomically; ``true_poses`` is not written."""
    m = measurements
    values = np.column_stack([m.targets, m.alpha_cmd, m.m1, m.m2])
    _write_table(path, MEASUREMENT_COLUMNS, values, "measurements")


def read_csv(path: str | os.PathLike, min_rows: int = 1) -> Measurements:
    """Read a measurement CSV; :class:`CSVFormatError` on anything malformed (see module doc)."""
    t = _read_table(path, MEASUREMENT_COLUMNS, min_rows)
    return Measurements(targets=t[:, 0:3], alpha_cmd=t[:, 3:7], m1=t[:, 7:9], m2=t[:, 9:11])


def write_targets_csv(path: str | os.PathLike, targets: npt.ArrayLike) -> None:
    """Write target poses (n, 3) [mm, mm, rad] as ``x_mm,y_mm,phi_deg`` atomically."""
    t, _ = as_batch(targets, 3, "targets", finite=False)
    _write_table(path, TARGET_COLUMNS, t, "targets")


def read_targets_csv(path: str | os.PathLike, min_rows: int = 1) -> FloatArray:
    """Read a targets CSV; returns (n, 3) [mm, mm, rad]."""
    return _read_table(path, TARGET_COLUMNS, min_rows)


def write_commands_csv(path: str | os.PathLike, targets: npt.ArrayLike, alpha_cmd: npt.ArrayLike) -> None:
    """Write targets (n, 3) [mm, mm, rad] and their commands (n, 4) [rad] as
    ``x_mm,y_mm,phi_deg,alpha1_deg..alpha4_deg`` atomically."""
    t, _ = as_batch(targets, 3, "targets", finite=False)
    a, _ = as_batch(alpha_cmd, N_CHAINS, "alpha_cmd", finite=False)
    if a.shape[0] != t.shape[0]:
        raise InputError(f"alpha_cmd: {a.shape[0]} rows, targets has {t.shape[0]}; nothing written")
    _write_table(path, COMMAND_COLUMNS, np.column_stack([t, a]), "commands")


def read_commands_csv(path: str | os.PathLike, min_rows: int = 1) -> tuple[FloatArray, FloatArray]:
    """Read a commands CSV; returns targets (n, 3) [mm, mm, rad] and alpha_cmd (n, 4) [rad]."""
    t = _read_table(path, COMMAND_COLUMNS, min_rows)
    return t[:, :3].copy(), t[:, 3:].copy()


