"""Accuracy metrics of Table V (SPEC §9): per DOF range, percentage reduction, RMS, max |δ|,
mean; position error |δ(x, y)| in mm and orientation in degrees."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from fourrrr.errors import InputError

#: The paper's Table V: (min, max) of δx, δy [mm] before and after, |δφ| max [deg] before and after.
PAPER_TABLE_V: dict[str, dict[str, Any]] = {
    "before": {"dx_mm": (-0.08, 0.21), "dy_mm": (-0.17, 0.22), "dphi_abs_max_deg": 0.30},
    "after": {"dx_mm": (-0.08, 0.08), "dy_mm": (-0.09, 0.05), "dphi_abs_max_deg": 0.14},
    "reduction_pct": {"dx": 44.8, "dy": 64.1, "dphi": 53.3},
}


@dataclass(frozen=True)
class ErrorStats:
    """Summary of pose errors over a set of poses. Lengths in mm, angles in degrees."""

    n: int
    dx_min_mm: float
    dx_max_mm: float
    dy_min_mm: float
    dy_max_mm: float
    dphi_min_deg: float
    dphi_max_deg: float
    dx_range_mm: float
    dy_range_mm: float
    dphi_range_deg: float
    dphi_abs_max_deg: float
    dx_rms_mm: float
    dy_rms_mm: float
    dphi_rms_deg: float
    dx_mean_mm: float
    dy_mean_mm: float
    dphi_mean_deg: float
    pos_rms_mm: float
    pos_max_mm: float
    pos_mean_mm: float

    def to_dict(self) -> dict:
        return asdict(self)


def error_stats(errors: npt.ArrayLike) -> ErrorStats:
    """Table V statistics of pose errors, shape (n, 3) [mm, mm, rad]."""
    e = np.asarray(errors, dtype=np.float64).reshape(-1, 3)
    if e.shape[0] == 0:
        raise InputError("error_stats: no poses")
    if not np.all(np.isfinite(e)):
        raise InputError("error_stats: errors must be finite")
    dx, dy, dphi = e[:, 0], e[:, 1], np.degrees(e[:, 2])
    pos = np.hypot(dx, dy)
    rms = lambda v: float(np.sqrt(np.mean(v**2)))  # noqa: E731
    return ErrorStats(
        n=int(e.shape[0]),
        dx_min_mm=float(dx.min()),
        dx_max_mm=float(dx.max()),
        dy_min_mm=float(dy.min()),
        dy_max_mm=float(dy.max()),
        dphi_min_deg=float(dphi.min()),
        dphi_max_deg=float(dphi.max()),
        dx_range_mm=float(np.ptp(dx)),
        dy_range_mm=float(np.ptp(dy)),
        dphi_range_deg=float(np.ptp(dphi)),
        dphi_abs_max_deg=float(np.abs(dphi).max()),
        dx_rms_mm=rms(dx),
        dy_rms_mm=rms(dy),
        dphi_rms_deg=rms(dphi),
        dx_mean_mm=float(dx.mean()),
        dy_mean_mm=float(dy.mean()),
        dphi_mean_deg=float(dphi.mean()),
        pos_rms_mm=rms(pos),
        pos_max_mm=float(pos.max()),
        pos_mean_mm=float(pos.mean()),
    )


def reduction_pct(before: ErrorStats, after: ErrorStats) -> dict[str, float]:
    """Table V's "percentage reduction" per DOF: 100 (1 − range_after / range_before).

    Reproduces the paper's 44.8 %, 64.1 %, 53.3 % from its ranges; for φ the paper's
    0.30° -> 0.14° are max |δφ|, so φ uses that.
    """
    return {
        "dx": 100.0 * (1.0 - after.dx_range_mm / before.dx_range_mm),
        "dy": 100.0 * (1.0 - after.dy_range_mm / before.dy_range_mm),
        "dphi": 100.0 * (1.0 - after.dphi_abs_max_deg / before.dphi_abs_max_deg),
    }


def format_table_v(rows: dict[str, ErrorStats], before_key: str | None = None, paper: bool = True) -> str:
    """A Table V-style text table: one row per method, with the paper's own values beside.

    rows: method name -> stats (insertion order kept); before_key: which row is "before
    calibration" for the percentage reductions (default: the first).
    """
    keys = list(rows)
    if not keys:
        raise InputError("format_table_v: no rows")
    before = rows[before_key or keys[0]]
    head = (
        f"{'method':<22}{'δx (mm)':>18}{'δy (mm)':>18}{'max|δφ| (°)':>13}{'RMS |δxy| (mm)':>16}{'red. x/y/φ (%)':>20}"
    )
    lines = [head, "-" * len(head)]
    for k in keys:
        s = rows[k]
        red = reduction_pct(before, s)
        red_s = "" if s is before else f"{red['dx']:.1f}/{red['dy']:.1f}/{red['dphi']:.1f}"
        # every column starts with a space of its own: a value wider than its column (a method that
        # leaves millimetres) pushes the row on, never into its neighbour; equal output where it fits
        lines.append(
            f"{k:<22} {s.dx_min_mm:>7.4f} ~ {s.dx_max_mm:<7.4f} {s.dy_min_mm:>7.4f} ~ {s.dy_max_mm:<7.4f}"
            f" {s.dphi_abs_max_deg:>12.4f} {s.pos_rms_mm:>15.4f} {red_s:>19}"
        )
    if paper:
        b, a, r = PAPER_TABLE_V["before"], PAPER_TABLE_V["after"], PAPER_TABLE_V["reduction_pct"]
        lines.append(
            f"{'paper: before':<22}{b['dx_mm'][0]:>8.2f} ~ {b['dx_mm'][1]:<7.2f}{b['dy_mm'][0]:>8.2f} ~ "
            f"{b['dy_mm'][1]:<7.2f}{b['dphi_abs_max_deg']:>13.2f}{'':>16}"
        )
        lines.append(
            f"{'paper: after':<22}{a['dx_mm'][0]:>8.2f} ~ {a['dx_mm'][1]:<7.2f}{a['dy_mm'][0]:>8.2f} ~ "
            f"{a['dy_mm'][1]:<7.2f}{a['dphi_abs_max_deg']:>13.2f}{'':>16}"
            f"{r['dx']:.1f}/{r['dy']:.1f}/{r['dphi']:.1f}".rjust(20)
        )
    return "\n".join(lines)


def format_per_point(errors: dict[str, npt.ArrayLike], points: npt.ArrayLike) -> str:
    """Per-point errors (the paper's Fig. 16 as text): one row per point, δx / δy [µm] and δφ [m°]
    per method.

    errors: method name -> (n, 3) errors [mm, mm, rad]; points: (n, 3) targets [mm, mm, rad].
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    arrs = {k: np.asarray(v, dtype=np.float64).reshape(-1, 3) for k, v in errors.items()}
    for k, e in arrs.items():
        if e.shape[0] != pts.shape[0]:
            raise InputError(f"format_per_point: {k!r} has {e.shape[0]} rows for {pts.shape[0]} points")
    width = max(24, *(len(k) + 2 for k in arrs))
    head = f"{'point':<22}" + "".join(f"{k:>{width}}" for k in arrs)
    sub = f"{'(x, y) [mm]':<22}" + "".join(f"{'δx, δy [µm]  δφ [m°]':>{width}}" for _ in arrs)
    lines = [head, sub, "-" * len(head)]
    for i, p in enumerate(pts):
        cells = "".join(
            f"{f'{e[i, 0] * 1e3:+6.1f} {e[i, 1] * 1e3:+6.1f}  {np.degrees(e[i, 2]) * 1e3:+6.1f}':>{width}}"
            for e in arrs.values()
        )
        lines.append(f"{f'P{i + 1} ({p[0]:g}, {p[1]:g})':<22}" + cells)
    return "\n".join(lines)
