"""The model-based reference of the RL benchmark: re-identify the robot's geometry from the task's
measurements, and follow it move by move where the instrument's last reading is observed.

The error the base compensator leaves at a target is, to first order in a geometric error vector
``θ`` (7n,) [rad or mm] (what the base's identification missed, and what a thermal expansion adds),
``e(x) = Je_W(x) θ``: the servo-weighted error-transfer matrix of :mod:`fourrrr.model.error_model` at the
target, on the robot's nominal geometry. Four methods of ours use it (:data:`VARIANTS`):

- ``static``: a ridge fit of ``θ`` to the measured errors of the budget's zero-correction moves
  (:func:`fit_geometric`, its ridge chosen on held-out runs, falling back to the base where it does
  not beat it there), commanding the base at ``target - Je_W θ``: a calibration with the budget;
- ``structured``: the static fit with the base's own joint-error basis beside the geometry (a reducer's
  transmission error, periodic in each joint's angle): the shipped model class re-identified on the
  budget's measurements;
- ``history``: the structured fit with a reducer's dead band, one more parameter per servo: ``b_n s_n``
  added to its angle error, ``s_n`` = ±1 the sign of the joint's move from the previous target to this
  one (nominal inverse kinematics): the approach direction, as a linear model of what backlash does;
- ``tracking`` (a task that observes the last reading): the structured model's parameters as a random
  walk followed by a Kalman filter from every reading (:class:`GeometricCompensator`), its start the
  structured fit. How fast the parameters walk and how far a new run starts from the fit are chosen on
  held-out runs, by how well the filter predicts each of their moves from the moves before: the data say whether, and how
  fast, the robot drifts; nothing of the simulator's thermal model is known to it.

Parameters are scaled to the RMS of their column over the calibration square (each then in mm of
platform displacement), so that one ridge and one random-walk step suit all of them.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from fourrrr.compensation.base import command_in_order
from fourrrr.errors import InputError
from fourrrr.model.description import RobotDescription
from fourrrr.model.error_model import transfer_matrix
from fourrrr.model.geometry import I_DALPHA, PARAMS_PER_CHAIN, Geometry
from fourrrr.model.joint_basis import approach_direction, is_directed, joint_error_columns
from fourrrr.model.kinematics import as_batch, inverse
from fourrrr.rl.spaces import FEEDBACK_SLOTS, HOME_POSE, spaces_of

__all__ = ["COLLECT_ROBOTS", "VARIANTS", "GeometricCompensator", "GeometricFit", "fit_geometric"]

FloatArray = npt.NDArray[np.float64]

#: The variants: name -> whether it reads the last measured error (and is run move by move).
VARIANTS = {"static": False, "structured": False, "history": False, "tracking": True}
DIRECTIONAL = ("history",)  # the variants with a dead band per servo
JOINT_BASIS = ("structured", "history", "tracking")  # the variants with the base's joint-error basis
# runs measured at once while collecting (the task's robot, each run its own noise and thermal history):
# few enough that each history is long enough to show a drift [-]
COLLECT_ROBOTS = 10
HELD_OUT_EVERY = 5  # every 5th run's moves choose the ridge and the filter's walk [-]
GRID_SIDE = 7  # the column scales' grid over the calibration square [points per side]
RIDGE_GRID = (1e-4, 1e-3, 1e-2, 0.1, 1.0, 10.0, 100.0)  # ridge on the scaled parameters [-]
WALK_GRID_MM = (0.0, 1e-5, 3e-5, 1e-4, 3e-4, 1e-3)  # a scaled parameter's step per move [mm]
START_GRID_MM = (0.0, 1e-3, 3e-3, 1e-2)  # a new run's robot from the fit, per scaled parameter [mm]
SCALE_CUT = 1e-9  # columns below this fraction of the largest scale carry nothing: dropped [-]


@dataclass(frozen=True)
class GeometricFit:
    """A fitted geometric error model: ``theta`` (p,) the scaled parameters [mm], ``cov`` (p, p) their
    posterior covariance [mm²], ``noise_mm`` (3,) the scatter of a reading about the model (δx, δy, r δφ)
    [mm], ``walk_mm`` the filter's step per move and ``start_mm`` a new run's spread [mm] (0, 0: static);
    ``ridge`` the one chosen, ``fell_back`` whether the fit lost to the base on the held-out moves."""

    robot: RobotDescription
    theta: FloatArray
    cov: FloatArray
    noise_mm: FloatArray
    walk_mm: float
    start_mm: float
    ridge: float
    fell_back: bool
    joint: Any = None  # the joint-error basis of the structured variant (the base's angle basis)


class _Features:
    """``diag(1, 1, r) Je_W(x) / scale``: (m, 3, p) [mm per scaled unit] at targets (m, 3); with a joint
    basis ``joint`` (the base's), its columns of each servo's joint error after the geometric ones."""

    def __init__(self, robot: RobotDescription, joint: Any = None):
        self.robot = robot
        self.geometry = Geometry.nominal(robot)
        self.joint = joint
        self.weight = np.array([1.0, 1.0, spaces_of(robot).orientation_weight_mm_per_rad])
        hw = spaces_of(robot).workspace_half_width_mm
        g = np.linspace(-hw, hw, GRID_SIDE)
        grid = np.column_stack([np.repeat(g, GRID_SIDE), np.tile(g, GRID_SIDE), np.zeros(GRID_SIDE**2)])
        raw = self._raw(grid, inverse(self.geometry, grid))
        scale = np.sqrt(np.mean(raw**2, axis=(0, 1)))
        keep = scale > SCALE_CUT * scale.max()
        self.inv_scale = np.where(keep, 1.0 / np.where(keep, scale, 1.0), 0.0)

    def _raw(self, targets: FloatArray, alpha: FloatArray) -> FloatArray:
        """Unscaled features at ``targets`` (m, 3) whose nominal joint angles are ``alpha`` (m, n) [rad]."""
        je = transfer_matrix(self.geometry, targets, weighted=True)
        if self.joint is not None:  # a joint error moves the pose as the joint's offset does, times its basis
            phi = self.joint(alpha, None)
            je = np.concatenate([je, joint_error_columns(je[:, :, I_DALPHA::PARAMS_PER_CHAIN], phi)], axis=2)
        return np.asarray(je * self.weight[None, :, None], dtype=np.float64)

    def __call__(self, targets: FloatArray, previous: FloatArray | None = None) -> FloatArray:
        """Features (m, 3, p) at ``targets`` (m, 3); with ``previous`` (m, 3) the targets moved from, n more
        (m, 3, p + n): each servo's angle column times the sign of its move (its dead band's side)."""
        x = np.asarray(targets, dtype=np.float64).reshape(-1, 3)
        alpha = inverse(self.geometry, x)
        f = self._raw(x, alpha) * self.inv_scale[None, None, :]
        if previous is None:
            return f
        geometric = slice(I_DALPHA, PARAMS_PER_CHAIN * self.robot.n_chains, PARAMS_PER_CHAIN)
        side = approach_direction(alpha, inverse(self.geometry, previous))  # (m, n)
        return np.concatenate([f, f[:, :, geometric] * side[:, None, :]], axis=2)


def angle_basis(joint: Any) -> Any:
    """The angle part of a structured model's joint basis (its dead-band column, if any, is the history
    variant's own term); a base without one: refused, naming what the structured variant needs."""
    if joint is None:
        raise InputError("the structured variant needs the base's joint-error basis (a structured residual model)")
    return joint.base if is_directed(joint) else joint


def _ridge(f: FloatArray, y: FloatArray, ridge: float) -> tuple[FloatArray, FloatArray]:
    """θ (p,) and (FᵀF + ridge I)⁻¹ (p, p) of features (k, 3, p), readings (k, 3) [mm]."""
    a = f.reshape(-1, f.shape[-1])
    gram_inv = np.linalg.inv(a.T @ a + ridge * np.eye(a.shape[1]))
    return gram_inv @ (a.T @ y.reshape(-1)), gram_inv


class _Filter:
    """The Kalman filter of a random-walk ``θ`` read through ``y = F θ + noise``."""

    def __init__(self, fit: GeometricFit):
        self.theta = fit.theta.copy()
        p = fit.theta.size
        self.cov = fit.cov + fit.start_mm**2 * np.eye(p)
        self._walk = fit.walk_mm**2 * np.eye(p)
        self._noise = np.diag(fit.noise_mm**2)

    def predict(self, f: FloatArray) -> FloatArray:
        """The predicted reading (3,) [mm] of a move with features ``f`` (3, p)."""
        return np.asarray(f @ self.theta, dtype=np.float64)

    def update(self, f: FloatArray, y: FloatArray) -> None:
        """Take a move's reading ``y`` (3,) [mm], then one move's walk."""
        ph = self.cov @ f.T
        gain = ph @ np.linalg.inv(f @ ph + self._noise)
        self.theta = self.theta + gain @ (y - f @ self.theta)
        self.cov = self.cov - gain @ ph.T
        self.cov = 0.5 * (self.cov + self.cov.T) + self._walk


def _one_step_mse(fit: GeometricFit, sequences: list[tuple[FloatArray, FloatArray]]) -> float:
    """Mean squared error [mm²] of the filter's prediction of each move from the moves before it, over
    ``sequences`` of (features (k, 3, p), readings (k, 3))."""
    total, count = 0.0, 0
    for f, y in sequences:
        kf = _Filter(fit)
        for i in range(len(y)):
            total += float(np.sum((y[i] - kf.predict(f[i])) ** 2))
            kf.update(f[i], y[i])
        count += len(y)
    return total / max(count, 1)


def fit_geometric(moves: Any, robot: RobotDescription, variant: str, joint: Any = None) -> GeometricFit:
    """The geometric error model (variant ``variant``; ``structured``: with ``joint``, the base's joint
    basis, :func:`angle_basis`) of zero-correction ``moves``
    (:class:`fourrrr.rl.supervised.Moves`: targets, previous targets, measured errors and which robot made
    each, one robot's rows in time order). Every ``HELD_OUT_EVERY``-th robot is held out: the ridge is
    the one that predicts its moves best (the base's zero where none beats it); ``tracking``: the filter's
    walk and start spread are the pair that predicts each of its moves best from the ones before. The
    final fit uses every row.
    """
    if variant not in VARIANTS:
        raise InputError(f"variant must be one of {', '.join(VARIANTS)}, got {variant!r}")
    target, err, robot_index = moves.target, moves.err, moves.robot_index
    if len(target) < 5:
        raise InputError(f"a fit needs at least 5 measured moves, got {len(target)}")
    joint = angle_basis(joint) if variant in JOINT_BASIS else None
    features = _Features(robot, joint)
    f = features(target, moves.previous if variant in DIRECTIONAL else None)
    y = err * features.weight
    runs = np.unique(robot_index)
    held = np.isin(robot_index, runs[HELD_OUT_EVERY - 1 :: HELD_OUT_EVERY])
    if not held.any():  # fewer runs than HELD_OUT_EVERY: each run's last fifth in time is held out
        held[int(0.8 * len(y)) :] = True
    train = ~held
    base_mse = float(np.mean(np.sum(y[held] ** 2, axis=1)))
    fits = {ridge: _ridge(f[train], y[train], ridge) for ridge in RIDGE_GRID}
    scores = {r: float(np.mean(np.sum((y[held] - f[held] @ fits[r][0]) ** 2, axis=1))) for r in RIDGE_GRID}
    ridge = min(scores, key=lambda r: scores[r])
    fell_back = scores[ridge] >= base_mse
    theta, gram_inv = fits[ridge]
    resid = y[train] - f[train] @ theta
    noise = np.sqrt(np.mean(resid**2, axis=0))
    fit = GeometricFit(robot, theta, gram_inv * float(np.mean(noise**2)), noise, 0.0, 0.0, ridge, fell_back, joint)
    if fell_back:
        fit = replace(fit, theta=np.zeros_like(theta), cov=np.zeros_like(gram_inv))
    if VARIANTS[variant]:
        # each held-out history from its start, or (split in time) each run's held-out end: never a row
        # the start was fitted on
        rows = [(robot_index == r) & held for r in np.unique(robot_index[held])]
        seqs = [(f[r], y[r]) for r in rows]
        trials = {
            (w, s): _one_step_mse(replace(fit, walk_mm=w, start_mm=s), seqs)
            for w in WALK_GRID_MM
            for s in START_GRID_MM
        }
        walk, start = min(trials, key=lambda k: trials[k])
        # the base itself only where the start is the base's and the filter does not move
        fit = replace(fit, walk_mm=walk, start_mm=start, fell_back=fell_back and walk == 0 and start == 0)
    if not fell_back:  # the chosen ridge on every row
        theta, gram_inv = _ridge(f, y, ridge)
        fit = replace(fit, theta=theta, cov=gram_inv * float(np.mean(noise**2)))
    return fit


class GeometricCompensator:
    """The base compensator at ``target - predicted error`` of a :class:`GeometricFit` (kind
    ``"geometric-reference"``). ``variant="tracking"`` reads the last measured error: it commands one
    move at a time (``needs_feedback``, :meth:`command_next`), each reading updating its filter, and
    :meth:`reset` starts a new run from the fit."""

    kind = "geometric-reference"

    def __init__(self, base: Any, fit: GeometricFit, variant: str):
        if variant not in VARIANTS:
            raise InputError(f"variant must be one of {', '.join(VARIANTS)}, got {variant!r}")
        self.base, self.fit, self.variant = base, fit, variant
        self.needs_feedback = VARIANTS[variant]
        self._features = _Features(fit.robot, fit.joint)
        self.reset()

    def reset(self) -> None:
        """A new run: the filter back at the fit, no move pending."""
        self._filter = _Filter(self.fit)
        self._pending: tuple[FloatArray, FloatArray] | None = None  # the last move's features and prediction

    def predicted_error(self, targets: FloatArray) -> FloatArray:
        """The fit's predicted error (m, 3) [mm, mm, rad] of the moves to ``targets`` (m, 3), in order (row
        i moves from row i - 1, row 0 from home)."""
        seq = np.asarray(targets, dtype=np.float64).reshape(-1, 3)
        prev = np.vstack([HOME_POSE.reshape(1, 3), seq[:-1]]) if self.variant in DIRECTIONAL else None
        f = self._features(seq, prev)
        return np.asarray(f @ self.fit.theta, dtype=np.float64) / self._features.weight

    def command(self, target_poses: npt.ArrayLike) -> FloatArray:
        if self.needs_feedback:
            raise InputError("the tracking variant reads the last measured error: command_next, one move at a time")
        seq = np.asarray(target_poses, dtype=np.float64).reshape(-1, 3)
        return command_in_order(self.base, seq - self.predicted_error(seq))

    def command_next(
        self, target_pose: npt.ArrayLike, previous_pose: npt.ArrayLike, last_error_mm: npt.ArrayLike
    ) -> FloatArray:
        """One move's command (n,) [rad] to ``target_pose`` (3,), the last reading ``last_error_mm`` (3,)
        (δx, δy, r δφ) [mm] of the move before (to ``previous_pose``, as :meth:`RLCompensator.command_next`).

        That move was commanded at its target less the prediction, so its reading plus the prediction
        is what the base alone would have read there: the filter's observation."""
        t, _ = as_batch(target_pose, 3, "target_pose")
        prev, _ = as_batch(previous_pose, 3, "previous_pose")
        err = np.asarray(last_error_mm, dtype=np.float64).reshape(-1)
        if err.shape != (FEEDBACK_SLOTS,) or not np.all(np.isfinite(err)):  # before the filter changes
            raise InputError(
                f"last_error_mm: expected {FEEDBACK_SLOTS} finite numbers (δx, δy, r δφ) [mm], got {err!r}"
            )
        if self._pending is not None:
            f_prev, predicted = self._pending
            self._filter.update(f_prev, err + predicted)
        t = t[:1]
        f = self._features(t)[0]
        predicted = self._filter.predict(f)
        self._pending = (f, predicted)
        aim = t - predicted / self._features.weight
        if getattr(self.base, "direction_dependent", False):  # its command depends on the move's start
            aim = np.vstack([prev[:1], aim])
        return command_in_order(self.base, aim)[-1]
