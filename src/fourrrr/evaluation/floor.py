"""The floors a fitted compensator is scored against, and the scoring of the accuracy study.

Two yardsticks, both in the simulator's own model class:

- the **fit floor** (:func:`fit_floor`): the true model class of the simulated robot (its
  geometry plus a per-chain transmission error made of the harmonics of the reducer's known period,
  :class:`PeriodicFeatures`, and where the robot has a dead band the backlash column of each joint's
  approach direction, :class:`DirectedFeatures`) fitted to the *same* noisy measurements a method gets. It is the best
  any method could do with that data; what a method leaves above it is the method's, not the data's.
- the **oracle** (:func:`oracle_compensator`): the true geometry, the true transmission error and
  the true dead band of the simulated robot, inverted exactly. What it leaves is what no deterministic compensator can
  remove: servo scatter and slips, encoder quantisation, joint clearance.

Both are inverted in joint space (:class:`JointErrorCompensator`): the command solves
``alpha_cmd + eps(alpha_cmd + dalpha, s) = IK(model, target)``, s each joint's direction from the
home command (every scored move comes from home), so the physical rest angles of the servos equal
the model's inverse kinematics.

:func:`score` moves the robot to a compensator's commands ``repeats`` times with paired noise
streams (the same seeds for every method) and replays the same commands on a noise-free copy of the
robot for the **bias part**; rows a compensator cannot command are NaN and counted.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from fourrrr.calibration import EPS_SCALE_RAD, Reidentification, reidentify, workspace_grid
from fourrrr.calibration.reidentify import joint_error
from fourrrr.errors import InputError, WorkspaceError
from fourrrr.evaluation.baseline import EVAL_SEED_OFFSET
from fourrrr.measure import LaserTracker, run_campaign
from fourrrr.measure.campaign import campaign_directions
from fourrrr.model.description import RobotDescription
from fourrrr.model.geometry import Geometry
from fourrrr.model.joint_basis import DirectedFeatures, PeriodicFeatures, approach_direction
from fourrrr.model.kinematics import as_batch, home_command, inverse, wrap_angle
from fourrrr.model.nongeometric import NonGeometric

FloatArray = npt.NDArray[np.float64]

FIXED_POINT_TOL_RAD = 1e-13  # joint-space fixed point converged: largest command change [rad]
FIXED_POINT_MAX_ITER = 60  # contraction ~ amp 2π H / period (paper: 0.05): 10 iterations suffice [-]
ACCURACY_GRID_SIDE = 13  # the 120 mm calibration square at 10 mm: 13 × 13 targets [-]
UM_PER_MM = 1e3
#: k of the coverage curve: |err| <= k sigma [-]
COVERAGE_KS = tuple(float(k) for k in np.round(np.arange(0.5, 3.01, 0.25), 2))


def transmission_basis(nongeometric: NonGeometric) -> PeriodicFeatures:
    """The :class:`PeriodicFeatures` of a robot's transmission error (its period, its number of harmonics)."""
    return PeriodicFeatures(nongeometric.transmission_period_rad, int(nongeometric.transmission_amp_rad.shape[1]))


def true_basis(nongeometric: NonGeometric) -> PeriodicFeatures | DirectedFeatures:
    """The robot's true model class of the joint error: :func:`transmission_basis`, with the backlash
    column where a dead band acts."""
    basis = transmission_basis(nongeometric)
    return DirectedFeatures(basis) if nongeometric.has_backlash else basis


def true_coefficients(nongeometric: NonGeometric) -> FloatArray:
    """The transmission error of ``nongeometric`` in :func:`transmission_basis` coordinates:
    shape (n, 2H) [EPS_SCALE_RAD] (zeros when the transmission error is switched off)."""
    amp = nongeometric.transmission_amp_rad
    phase = np.asarray(nongeometric.transmission_phase_rad, dtype=np.float64)
    coef = np.concatenate([amp * np.cos(phase), amp * np.sin(phase)], axis=1) / EPS_SCALE_RAD
    return coef if nongeometric.transmission_on else np.zeros_like(coef)


class JointErrorCompensator:
    """Inverse kinematics of ``geometry`` with a known joint error inverted exactly.

    joint_error: (link angles (m, n) [rad], approach directions (m, n)) -> the error the servo adds
    there (m, n) [rad]. The command solves ``a + joint_error(a + dalpha, s(a)) = IK(geometry,
    target)`` by fixed-point iteration (to :data:`FIXED_POINT_TOL_RAD`), s(a) the direction of each
    joint's move from the nominal home command (every scored move comes from home). A yardstick of
    the accuracy study, not a model file kind.
    """

    def __init__(
        self,
        geometry: Geometry,
        joint_error: Callable[[FloatArray, FloatArray], FloatArray],
        kind: str = "joint-error",
        mode: int = 1,
        reidentification: Reidentification | None = None,
    ):
        self.geometry = geometry
        self.joint_error = joint_error
        self.kind = kind
        self.mode = mode
        self.reidentification = reidentification
        self.home = home_command(Geometry.nominal(geometry.robot), mode=mode)

    def command(self, target_poses: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Commands (n,) or (m, n) [rad] for targets (3,) or (m, 3) [mm, mm, rad], each from home."""
        t, single = as_batch(target_poses, 3, "target_poses")
        ik = inverse(self.geometry, t, mode=self.mode)
        a = ik.copy()
        for _ in range(FIXED_POINT_MAX_ITER):
            s = approach_direction(a, self.home[None, :])
            new = ik - self.joint_error(a + self.geometry.dalpha[None, :], s)
            change = float(np.max(np.abs(new - a), initial=0.0))
            a = new
            if change < FIXED_POINT_TOL_RAD:
                break
        return a[0] if single else a

    def save(self, path: Any) -> None:
        raise InputError(f"{self.kind}: a yardstick of the accuracy study, not a model file; nothing written to {path}")


def linear_joint_error(basis: Any, coef: FloatArray) -> Callable[[FloatArray, FloatArray], FloatArray]:
    """``eps_n = EPS_SCALE_RAD * basis(link, s)_n @ coef_n`` (as ``calibration.reidentify`` models it):
    (link angles (m, n) [rad], directions (m, n)) -> (m, n) [rad]; coef: (n, basis.width) [EPS_SCALE_RAD]."""
    c = np.asarray(coef, dtype=np.float64)
    return lambda link, s: joint_error(basis(link, s), c)


def true_joint_error(nongeometric: NonGeometric) -> Callable[[FloatArray, FloatArray], FloatArray]:
    """The simulated servo's deterministic error at link angles (m, n) [rad] reached in directions
    (m, n): the dead band's lag ``-s b / 2`` (where one acts), then the transmission error at the
    output's angle (``NonGeometric.rest_angles`` without its noise)."""
    half = 0.5 * nongeometric.backlash_rad if nongeometric.has_backlash else None

    def eps(link: FloatArray, s: FloatArray) -> FloatArray:
        lag = np.zeros_like(link) if half is None else -s * half[None, :]
        return lag + nongeometric.transmission(link + lag)

    return eps


def fit_floor(
    geometric_model: Geometry,
    alpha_cmd: FloatArray,
    measured: FloatArray,
    nongeometric: NonGeometric,
    approach_cmd: FloatArray | None = None,
    **reidentify_kwargs: Any,
) -> JointErrorCompensator:
    """The fit floor: the robot's true model class fitted to a campaign, inverted exactly.

    geometric_model: the start (a geometric calibration of the campaign); alpha_cmd: (m, n) [rad];
    measured: (m, 3) [mm, mm, rad]; nongeometric: the simulated robot's, for its transmission period
    and number of harmonics only (never its amplitudes), and whether a dead band acts (never its
    width): then the directions of ``approach_cmd`` (m, n) [rad] (None: every pose from the nominal
    home command). ``reidentify_kwargs`` go to ``calibration.reidentify``. The fit is on the
    compensator's ``reidentification``.
    """
    basis = true_basis(nongeometric)
    direction = campaign_directions(alpha_cmd, approach_cmd, home_command(Geometry.nominal(geometric_model.robot)))
    fit = reidentify(geometric_model, alpha_cmd, measured, basis, direction=direction, **reidentify_kwargs)
    return JointErrorCompensator(fit.geometry, linear_joint_error(basis, fit.coef), "floor", reidentification=fit)


def oracle_compensator(robot: Any) -> JointErrorCompensator:
    """Perfect knowledge: the simulated robot's true geometry, transmission error and dead band
    (``robot.geometry``, ``robot.nongeometric``) inverted exactly."""
    return JointErrorCompensator(robot.geometry, true_joint_error(robot.nongeometric), "oracle")


def noise_free_copy(robot: Any) -> Any:
    """The same simulated robot (its class, geometry, stiffness, every other error source) with the
    servo noise and slips switched off: what the bias part of a score is measured on."""
    return type(robot)(robot.geometry, replace(robot.nongeometric, noise_on=False), seed=0, stiffness=robot.stiffness)


def dense_targets(robot: RobotDescription) -> FloatArray:
    """The dense grid: the robot's calibration square (paper: 120 mm) at 10 mm on the paper's robot,
    :data:`ACCURACY_GRID_SIDE` ² targets at phi = 0, shape (169, 3) [mm, mm, rad]."""
    return workspace_grid(ACCURACY_GRID_SIDE, robot.workspace.calibration_half_width_mm)


def repeat_seed(seed: int, r: int) -> list[int]:
    """Noise stream of repeat r: repeat 0 is ``evaluation.evaluate``'s (``[seed, EVAL_SEED_OFFSET]``)."""
    return [seed, EVAL_SEED_OFFSET] if r == 0 else [seed, EVAL_SEED_OFFSET, r]


@dataclass(frozen=True)
class Score:
    """One compensator on one robot. errors: (repeats, m, 3) true errors of each move (repeat 0: the
    single pass ``evaluation.evaluate`` gives) [mm, mm, rad]; bias: (m, 3) true errors of the same
    commands on the noise-free copy; rows the compensator could not command are NaN."""

    targets: FloatArray
    errors: FloatArray
    bias: FloatArray

    @property
    def commanded(self) -> npt.NDArray[np.bool_]:
        """(m,) rows that were commanded and moved."""
        return np.all(np.isfinite(self.errors), axis=(0, 2))

    @property
    def n_failed(self) -> int:
        return int(np.sum(~self.commanded))

    def rms_um(self, which: str = "single") -> float:
        """RMS |δ(x, y)| [µm] over the commanded rows: ``single`` (repeat 0), ``repeats`` (every move), ``bias``."""
        e = {"single": self.errors[:1], "repeats": self.errors, "bias": self.bias[None]}[which]
        return pos_rms_um(e[:, self.commanded])


def pos_rms_um(errors: npt.ArrayLike) -> float:
    """RMS |δ(x, y)| [µm] of errors (..., 3) [mm, mm, rad] (NaN when empty)."""
    e = np.asarray(errors, dtype=np.float64).reshape(-1, 3)
    if e.size == 0:
        return math.nan
    return float(np.sqrt(np.mean(e[:, 0] ** 2 + e[:, 1] ** 2)) * UM_PER_MM)


def commands_or_nan(compensator: Any, points: FloatArray, n_chains: int) -> FloatArray:
    """``compensator.command(points)`` (m, n) [rad], with NaN rows where a point cannot be commanded."""
    try:
        return np.asarray(compensator.command(points), dtype=np.float64).reshape(len(points), n_chains)
    except WorkspaceError:
        out = np.full((len(points), n_chains), np.nan)
        for i, p in enumerate(points):
            try:
                out[i] = compensator.command(p[None])[0]
            except WorkspaceError:
                pass
        return out


def _move(robot: Any, cmds: FloatArray, points: FloatArray, noise: list[int], frame: Any = None) -> FloatArray:
    """True errors (m, 3) of moving ``robot`` (home between poses) to ``cmds``; noise: its stream. With
    ``frame`` (an :class:`~fourrrr.measure.setup.InstrumentSetup`), the tool pose's error in its frame."""
    out = np.full_like(points, np.nan)
    ok = np.all(np.isfinite(cmds), axis=1)
    if not ok.any():
        return out
    robot.reseed(noise)
    # the tracker's readings are not scored (the truth is); its stream is evaluate's all the same
    tracker = LaserTracker(seed=[noise[0], noise[1] + 1, *noise[2:]])
    try:
        m = run_campaign(robot, tracker, points[ok], commands=cmds[ok], progress=False)
    except WorkspaceError:  # commanded, but out of the physical robot's reach
        return out
    if m.true_poses is None:
        raise InputError("score: the robot reports no true poses (a simulator is needed)")
    if frame is None:
        out[ok] = m.true_poses - points[ok]
    else:
        err = frame.tool_points(m.true_poses) - frame.tool_points(points[ok])
        err[:, 2] = wrap_angle(err[:, 2])
        out[ok] = err
    return out


def score(
    robot: Any,
    compensator: Any,
    points: npt.ArrayLike,
    seed: int,
    repeats: int = 1,
    *,
    bias: bool = True,
    noise_free: Any = None,
    frame: Any = None,
) -> Score:
    """Score ``compensator`` on simulated ``robot`` at ``points`` (m, 3) [mm, mm, rad].

    Each of ``repeats`` passes reseeds the robot (:func:`repeat_seed`, so every method sees the same
    noise) and moves to each point from home; repeat 0 is ``evaluation.evaluate(seed=seed)``'s
    single pass. The bias part replays the same commands on ``noise_free`` (default: a
    :func:`noise_free_copy` of the robot); ``bias=False`` leaves it NaN. ``frame``: an instrument's
    setup; the errors are then the true tool pose's in its frame (the points stay the base-frame poses
    whose place in it the compensator is asked for).
    """
    if repeats < 1:
        raise InputError(f"repeats must be >= 1, got {repeats}")
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    cmds = commands_or_nan(compensator, pts, robot.geometry.n_chains)
    errors = np.stack([_move(robot, cmds, pts, repeat_seed(seed, r), frame) for r in range(repeats)])
    quiet = None if not bias else (noise_free if noise_free is not None else noise_free_copy(robot))
    b = _move(quiet, cmds, pts, [0, 0], frame) if quiet is not None else np.full_like(pts, np.nan)
    return Score(pts, errors, b)


def coverage(
    errors: npt.ArrayLike, sigma: npt.ArrayLike, ks: Sequence[float] = COVERAGE_KS
) -> dict[str, list[float] | float | int]:
    """How often a predictive sigma covers the true error, over the finite rows.

    errors, sigma: (m, 3) [mm, mm, rad] true errors and predicted standard deviations. For each k:
    ``x`` / ``y`` the fraction with |err_x| <= k sigma_x (resp. y), ``both`` with both at once,
    ``radial`` with |err_xy| <= k sigma_r, sigma_r = hypot(sigma_x, sigma_y). References for a
    Gaussian error of that sigma: per axis erf(k / sqrt 2) (95.4 % at k = 2); radial, for an isotropic
    one, 1 - exp(-k²) (|err|² / sigma² is chi² with 2 degrees of freedom, sigma_r² = 2 sigma²).
    """
    e = np.asarray(errors, dtype=np.float64).reshape(-1, 3)
    s = np.asarray(sigma, dtype=np.float64).reshape(-1, 3)
    if e.shape != s.shape:
        raise InputError(f"coverage: errors {e.shape} and sigma {s.shape} differ in shape")
    ok = np.all(np.isfinite(e[:, :2]), axis=1) & np.all(np.isfinite(s[:, :2]), axis=1)
    e, s = e[ok], s[ok]
    ax, ay = np.abs(e[:, 0]), np.abs(e[:, 1])
    r, sr = np.hypot(e[:, 0], e[:, 1]), np.hypot(s[:, 0], s[:, 1])
    k = np.asarray(ks, dtype=np.float64)[:, None]
    n = max(len(e), 1)
    return {
        "k": [float(v) for v in k[:, 0]],
        "x": (np.sum(ax <= k * s[:, 0], axis=1) / n).tolist(),
        "y": (np.sum(ay <= k * s[:, 1], axis=1) / n).tolist(),
        "both": (np.sum((ax <= k * s[:, 0]) & (ay <= k * s[:, 1]), axis=1) / n).tolist(),
        "radial": (np.sum(r <= k * sr, axis=1) / n).tolist(),
        "gauss_axis": [math.erf(v / math.sqrt(2)) for v in k[:, 0]],
        "gauss_radial_isotropic": [1 - math.exp(-(v**2)) for v in k[:, 0]],
        "n": int(len(e)),
    }
