"""The outlier screen of a campaign that measures a target several times (see
:func:`screen_repeated`); without a repeated target it is :mod:`fourrrr.calibration.outliers`'s."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from fourrrr.calibration.outlier_screen import REPEAT_MIN_SIZE, OutlierScreen
from fourrrr.calibration.outliers import (
    OUTLIER_MARGIN,
    FitResult,
    fit_ours,
    not_converged,
    outlier_threshold,
    point_distances,
    screen_floor,
    screen_rows,
    tracker_point_offsets,
)
from fourrrr.calibration.pose_count import identifiable_parameters
from fourrrr.errors import CalibrationError
from fourrrr.measure import repeat_groups, repeat_outliers, repeatability
from fourrrr.model.geometry import Geometry
from fourrrr.model.kinematics import wrap_angle


def _group_medians(
    values: npt.NDArray[np.float64], groups: npt.NDArray[np.int64], present: npt.NDArray[np.int64]
) -> npt.NDArray[np.float64]:
    """The median (k, c) of the rows of ``values`` (m, c) of each group of ``present`` (k,), sorted, every
    one of which has a row. Groups of one size at a time, as one batch: a loop over targets that
    scanned every row for each took 60 s on a 10^5-row campaign."""
    order = np.argsort(groups, kind="stable")
    g, v = groups[order], values[order]
    starts = np.flatnonzero(np.r_[True, g[1:] != g[:-1]])
    sizes = np.diff(np.r_[starts, len(g)])
    out = np.empty((len(starts), values.shape[1]))
    for size in np.unique(sizes):
        which = np.flatnonzero(sizes == size)
        rows = starts[which][:, None] + np.arange(size)[None, :]
        out[which] = np.median(v[rows], axis=1)
    return out


def screen_repeated(
    base: Geometry,
    targets: npt.NDArray[np.float64],
    alpha_cmd: npt.NDArray[np.float64],
    measured: npt.NDArray[np.float64],
    max_iter: int,
    points: tuple[npt.ArrayLike, npt.ArrayLike] | None = None,
    sigma: npt.ArrayLike | None = None,
) -> tuple[OutlierScreen, FitResult]:
    """:func:`screen_rows` for a campaign that may measure a target several times.

    Leaving one row out is not leaving its pose out: its repeats stay in the fit and pull it toward
    the row (a wrong target typed for all of them would hide itself), and the geometric test's scale
    (the unmodelled transmission error, ~50-190 µm) is far above a slip of its repeats (~10 µm). So:
    each row is judged against its own repeats (:func:`fourrrr.measure.repeat_outliers`, scale the
    robust repeatability, never below the tracker noise, at the Gaussian Bonferroni bound: repeats of
    one move share every systematic error, so no margin for them); each target's robust centre (the
    median of its unflagged rows) is judged by :func:`screen_rows` as one pose; a flagged row is a slip
    unless it is further from its repeats than the geometric bound allows any pose to be from the fit
    (then it is dropped like an outlier); the final fit uses every row neither dropped nor a slip.
    Without a repeated target this is :func:`screen_rows`, unchanged.
    """
    n = measured.shape[0]
    groups = repeat_groups(targets)
    counts = np.bincount(groups)
    if counts.max() < 2:
        return screen_rows(base, targets, alpha_cmd, measured, max_iter, points, sigma)
    err = measured - targets
    err[:, 2] = wrap_angle(err[:, 2])
    dist_off = dist_score = None
    mid = np.zeros(())  # the campaign's median point distance, once known [mm]
    bad = np.zeros(n, dtype=bool)
    if points is not None:
        dist_off, dist_score, mid = point_distances(points)
        bad = dist_score > outlier_threshold(n)
    rep = repeatability(err[~bad], groups[~bad])
    floor = screen_floor(sigma)
    rep_scale = floor if rep is None else np.maximum(floor, rep.robust_sigma)
    judged = ~bad & (counts[groups] >= REPEAT_MIN_SIZE)
    rep_bound = outlier_threshold(max(int(judged.sum()), 1)) / OUTLIER_MARGIN
    rdev, rscore = np.full((n, 3), np.nan), np.full(n, np.nan)
    rdev[~bad], rscore[~bad], flag_ok = repeat_outliers(err[~bad], groups[~bad], rep_scale, rep_bound, REPEAT_MIN_SIZE)
    flagged = np.zeros(n, dtype=bool)
    flagged[~bad] = flag_ok
    use = ~bad & ~flagged  # the rows each target's centre is taken from
    present = np.unique(groups[use])
    centre = _group_medians(err[use], groups[use], present)
    cmd = _group_medians(alpha_cmd[use], groups[use], present)
    first = np.full(counts.size, -1)
    first[groups[::-1]] = np.arange(n)[::-1]  # each target's first row
    tg = targets[first[present]].reshape(-1, 3)
    pose_screen, _ = screen_rows(base, tg, cmd, tg + centre, max_iter, sigma=sigma)
    where = np.full(counts.size, -1)
    where[present] = np.arange(present.size)
    gi = where[groups]  # each row's target in the pose screen (-1: none of its rows is usable)
    off = err - np.where(gi[:, None] >= 0, centre[np.maximum(gi, 0)], err)  # deviation from its target's centre
    residuals = pose_screen.residuals[np.maximum(gi, 0)] + off
    own = np.max(np.abs(off) / pose_screen.scale, axis=1)  # a row's distance from its repeats, geometric units
    score = np.maximum(pose_screen.score[np.maximum(gi, 0)], own)
    group_out = np.zeros(counts.size, dtype=bool)
    group_out[present[list(pose_screen.dropped)]] = True
    dropped = bad | (gi < 0) | group_out[groups] | (flagged & (own > pose_screen.threshold))
    slips = flagged & ~dropped
    kept = ~dropped & ~slips
    need = identifiable_parameters(targets[kept], base)
    if np.unique(groups[kept]).size < need:
        raise CalibrationError(
            f"{int((~kept).sum())} of {n} measured rows disagree with the fit of the rest or with their repeats, "
            f"too many to drop (fewer than the {need} distinct poses a fit needs would be left): the data do not fit "
            f"this robot's model (wrong robot description, units or commands?)"
        )
    fit = fit_ours(base, alpha_cmd[kept], measured[kept], max_iter, sigma)
    if not fit.converged:
        raise not_converged(fit, max_iter)
    screen = OutlierScreen(
        residuals,
        pose_screen.scale,
        score,
        pose_screen.threshold,
        tuple(int(j) for j in np.flatnonzero(dropped)),
        dist_score,
        dist_off,
        None if points is None else tracker_point_offsets(points, residuals, float(mid)),
        slips=tuple(int(j) for j in np.flatnonzero(slips)),
        repeat_deviation=rdev,
        repeat_score=rscore,
        repeat_scale=rep_scale,
        repeat_threshold=rep_bound,
    )
    return screen, fit
