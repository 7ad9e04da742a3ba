"""Capacity chosen from the data: cross-validation over the structured model's candidates.

The candidates: the geometric calibration + IDW (the project's default, the fallback of every
learned model), the re-identified geometry with a linear joint error on a basis of each chain's
angle — a generic half-range Fourier series of ``h`` harmonics over the data's span for each ``h``
of :data:`HARMONIC_CANDIDATES`, and the harmonics of the reducer periods a screen finds in the data
(:func:`screen_periods`) — and the best of those with the residual MLP on top.

A reducer's transmission error is periodic in the joint angle; its period is a property of the
drive (360°/N of joint angle), not of the plan. The screen scores every period of
:data:`PERIOD_COUNTS` (with :data:`PERIOD_HARMONICS` harmonics) by the same leave-one-target-out
identity on the fit linearised at the geometric calibration (milliseconds each), and the best
:data:`PERIOD_KEEP` are fitted in full and cross-validated with the rest. Where the data show a
period, its basis continues past the measured poses as the error itself does; a half-range
series can only be held at its edge value there (measured, paper-no-backlash preset robots 0..2, 100
scattered poses: dense-grid bias 6.5..7.0 µm with the best half-range basis, its error at the
square's corners up to 58 µm).

Scores are *leave-one-target-out* (a target measured several times is left out with all its
repeats, so a repeat never scores its twin):

- a linear candidate's by the exact identity of a regularised least-squares fit, from the fit on
  every pose: the left-out residual of target g is ``(I - H_gg)^-1 r_g``, H the hat matrix of the
  converged (linearised, Huber-weighted) Gauss-Newton. k-fold refits would score each candidate
  with a fifth fewer poses, which at 48 poses leaves the large bases underdetermined and picks a
  basis too small for the full data (measured on the varied-phi plan: 6 harmonics chosen, 8.0 µm
  of bias on P1..P8, where 12 give 2.8);
- the baseline's with its geometry fitted on every pose and the IDW of each target's residual
  from the *other* targets' residuals (a little optimistic for the baseline, never against it);
- the MLP, which has no such identity, by k-fold refits beside its linear model on the same
  folds: it is chosen only when it beats it by more than one standard error of the linear
  model's score (the one-standard-error rule: the simpler model stands), and beats the linear
  model's leave-one-target-out score as well (:func:`mlp_stands`).

Each pose's term is its squared residual in noise units up to ``CV_CAP`` robust scales and
linear beyond (Huber's loss: a servo slip in a left-out pose says little about a candidate).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from fourrrr.calibration import Reidentification, reidentify
from fourrrr.calibration.reidentify import (
    REID_RIDGE_EPS,
    REID_RIDGE_GEOM,
    joint_error_prediction,
    pose_jacobian,
    pose_rms,
    robust_scale,
)
from fourrrr.compensation.residual_mlp.features import (
    DirectedFeatures,
    FourierFeatures,
    JointFeatures,
    PeriodicFeatures,
    dalpha_transfer,
)
from fourrrr.compensation.residual_mlp.folds import CV_FOLDS, loo_residuals, unweigh
from fourrrr.model import forward
from fourrrr.model.error_model import transfer_matrix
from fourrrr.model.geometry import Geometry
from fourrrr.model.joint_basis import PERIOD_COUNTS, PERIOD_HARMONICS

INTERVAL_K = 2.0  # the predictive σ is set so that ±INTERVAL_K σ holds as much as a Gaussian's would [-]
HARMONIC_CANDIDATES = (2, 4, 6, 8, 12, 16)  # Fourier harmonics per chain tried by cross-validation [-]
# reducer periods screened: model.joint_basis.PERIOD_COUNTS, 360°/N of joint angle for N = 2..60
# (180° .. 6°; the paper-no-backlash preset's is N = 24). Beyond 60 the paper's 20 mm grid samples a chain's
# angle less than twice a period
PERIOD_KEEP = 2  # the screen's best (period, harmonics) pairs fitted in full and cross-validated [-]
MLP_WEIGHT_DECAY = 1.0  # the MLP candidate's weight decay (noise units); 0.1 interpolated the noise at 48 poses
CV_ENSEMBLE = 2  # ensemble members of the MLP inside the cross-validation [-]
CV_CAP = 4.0  # a left-out pose's loss turns from quadratic to linear at CV_CAP robust scales [-]
BASELINE = "geometric+idw"
MLP = "mlp"
LOO = "leave-one-target-out"


def supported_harmonics(
    harmonics: tuple[int, ...], n_targets: int, identifiable: int, n_chains: int
) -> tuple[int, ...]:
    """Those of ``harmonics`` whose re-identification the data can determine with a target left out:
    its unknowns (``identifiable`` geometric parameters + 2 ``n_chains`` h joint-error coefficients)
    at most the 3 (``n_targets`` - 1) equations of the other targets. Beyond that the fit is decided
    by its ridge, not the data, and its left-out score means nothing (a 5RRR on 48 poses scored
    402 and 3,102 µm at h = 12 and 16)."""
    return tuple(h for h in harmonics if determined(identifiable, 2 * n_chains * int(h), n_targets))


def determined(identifiable: int, joint_unknowns: int, n_targets: int) -> bool:
    """Whether a linear candidate of ``identifiable`` geometric parameters and ``joint_unknowns``
    joint-error coefficients is determined by the 3 (``n_targets`` - 1) equations left when a target
    is left out (:func:`supported_harmonics`)."""
    return identifiable + joint_unknowns <= 3 * (int(n_targets) - 1)


def linear_name(h: int) -> str:
    return f"linear-h{h}"


def periodic_name(n: int, h: int) -> str:
    """e.g. ``periodic-24x-h2``: 2 harmonics of the period 360°/24."""
    return f"periodic-{n}x-h{h}"


BACKLASH_SUFFIX = "+backlash"  # a candidate's name with the approach-direction column (a dead band per joint)
# the best linear candidates (by their leave-one-target-out score) that are cross-validated again with the
# backlash column as well [-]: the direction is a step the smooth bases of the others cannot fit either way
BACKLASH_TWINS = 2


@dataclass(frozen=True)
class Candidate:
    """One model of the cross-validation: ``harmonics`` 0 is the baseline; ``period_count`` N > 0: the
    basis is the harmonics of the period 360°/N (else a half-range series); ``mlp`` adds the MLP;
    ``backlash``: the basis has the approach-direction column too (a reducer's dead band per joint)."""

    name: str
    harmonics: int = 0
    mlp: bool = False
    period_count: int = 0
    backlash: bool = False

    def basis(self, span_alpha: npt.NDArray[np.float64]) -> JointFeatures:
        """This candidate's joint-angle basis; a half-range series spans the link angles span_alpha (k, n) [rad]."""
        base = (
            PeriodicFeatures.of_count(self.period_count, self.harmonics)
            if self.period_count
            else FourierFeatures.from_angles(span_alpha, self.harmonics)
        )
        return DirectedFeatures(base) if self.backlash else base

    def with_backlash(self) -> Candidate:
        """This candidate with the approach-direction column."""
        return Candidate(self.name + BACKLASH_SUFFIX, self.harmonics, self.mlp, self.period_count, True)


@dataclass
class Selection:
    """The cross-validation's outcome: the chosen candidate and every candidate's score.

    scores: name -> {"score": mean capped squared residual [noise units²], "se": its standard error,
    "rms_xy_um": left-out RMS position residual [µm], "rms_mm_mm_rad": (3,) RMS per DOF, "method"}.
    """

    chosen: Candidate
    candidates: list[Candidate]
    scores: dict[str, dict] = field(default_factory=dict)
    folds: int = CV_FOLDS
    rule: str = ""
    subsample: dict | None = None  # {"targets": scored, "of": the campaign's, "seed"} when not all were
    why: str = ""  # why the chosen one, in a few words (the report prints it)
    held_back: tuple[str, ...] = ()  # candidates scored but not eligible (+backlash twins within a standard error)

    def to_dict(self) -> dict:
        extra: dict = {} if self.subsample is None else {"subsample": self.subsample}
        if self.why:
            extra["why"] = self.why
        if self.held_back:
            extra["held_back"] = list(self.held_back)
        return {
            "chosen": self.chosen.name,
            "harmonics": self.chosen.harmonics,
            "period_count": self.chosen.period_count,
            "mlp": self.chosen.mlp,
            "backlash": self.chosen.backlash,
            "folds": self.folds,
            "rule": self.rule,
            "curve": [{"candidate": c.name, **self.scores[c.name]} for c in self.candidates if c.name in self.scores],
            **extra,
        }


def mlp_stands(l_lin: npt.NDArray[np.float64], l_mlp: npt.NDArray[np.float64], full_score: float) -> bool:
    """Whether the MLP is kept over its linear model: its k-fold loss terms ``l_mlp`` (m,) beat the
    linear model's on the same folds ``l_lin`` (m,) by more than one standard error of the linear
    model's score, *and* beat the linear model's leave-one-target-out score ``full_score``.

    The k-fold linear twin is handicapped, a fifth of the poses short: a basis near what 48 poses
    identify refits badly on 38. An MLP on top then repairs the handicap, not the model (measured:
    paper-no-backlash preset robot 1 on a D-optimal-φ grid plan, the linear twin 25.1 against 10.5 left out,
    the MLP 16.1 and kept by the paired rule alone; it doubled the bias at P1..P8, 5.8 µm against
    the floor's 2.8)."""
    mean_mlp = float(np.mean(l_mlp))
    return mean_mlp < float(np.mean(l_lin)) - standard_error(l_lin) and mean_mlp < full_score


def backlash_stands(with_term: dict, without: dict) -> bool:
    """Whether a ``+backlash`` candidate's score (a :func:`summary`) beats the same basis without the
    term by more than one standard error of the latter's (the one-standard-error rule: the simpler
    model stands, so a robot without a dead band keeps the model it had)."""
    return float(with_term["score"]) < float(without["score"]) - float(without["se"])


def standard_error(loss: npt.NDArray[np.float64]) -> float:
    """The standard error of a score, the mean of its loss terms (m,) (0 for a single term)."""
    return float(np.std(loss, ddof=1) / np.sqrt(len(loss))) if len(loss) > 1 else 0.0


def capped_loss(
    resid: npt.NDArray[np.float64], weights: npt.NDArray[np.float64], scale: float
) -> npt.NDArray[np.float64]:
    """Per-pose score terms: residuals (m, 3) [mm, mm, rad] in noise units (weights (3,) 1/σ), the
    RMS over the DOF u, scored u² up to c = CV_CAP scales and 2 c u - c² beyond (Huber's loss,
    doubled): shape (m,). Linear, not capped, beyond c: a slip counts no more than its size, and a
    candidate that cannot predict a pose at all is not excused by a cap."""
    u = pose_rms(resid * weights[None, :])
    c = CV_CAP * scale
    return np.where(u <= c, u**2, 2.0 * c * u - c**2)


def interval_sigma(resid: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Per column, the σ whose ±``INTERVAL_K`` σ holds a Gaussian's share of the residuals (m, k):
    (k,), in the residuals' units. A servo that slips now and then makes the scatter heavy-tailed, so its RMS
    holds fewer than that at ±2 RMS (the paper-no-backlash preset's kind of scatter: 92 %)."""
    level = math.erf(INTERVAL_K / math.sqrt(2.0))
    return np.quantile(np.abs(resid), level, axis=0) / INTERVAL_K


def summary(
    resid: npt.NDArray[np.float64],
    loss: npt.NDArray[np.float64],
    method: str,
    gain: npt.NDArray[np.float64] | None = None,
) -> dict:
    """A candidate's scores from its left-out residuals (m, 3) [mm, mm, rad] and loss terms (m,);
    with ``gain`` (m, 3), :func:`~fourrrr.compensation.residual_mlp.features.joint_scatter_gain` at
    the rows' poses, also the joint scatter that explains the x and y residuals together [rad]."""
    out = {
        "score": float(np.mean(loss)),
        "se": standard_error(loss),
        "rms_xy_um": float(np.sqrt(np.mean(resid[:, 0] ** 2 + resid[:, 1] ** 2)) * 1e3),
        "rms_mm_mm_rad": [float(v) for v in np.sqrt(np.mean(resid**2, axis=0))],
        "interval_sigma_mm_mm_rad": [float(v) for v in interval_sigma(resid)],
        "method": method,
    }
    if gain is not None:
        # x and y pooled: both read the same servos' scatter, through the kinematics, so together
        # they estimate it from twice the rows (one campaign's y alone read 2.3 µm where the robot's
        # moves scatter 3.4 µm, paper-no-backlash preset noise seed 0)
        z = (resid[:, :2] / gain[:, :2]).reshape(-1, 1)
        out["joint_rms_rad"] = float(np.sqrt(np.mean(z**2)))
        out["joint_interval_sigma_rad"] = float(interval_sigma(z)[0])
    return out


def fit_candidate(
    start: Geometry,
    alpha_cmd: npt.NDArray[np.float64],
    measured: npt.NDArray[np.float64],
    candidate: Candidate,
    noise: npt.NDArray[np.float64],
    span_alpha: npt.NDArray[np.float64] | None = None,
    direction: npt.NDArray[np.float64] | None = None,
) -> tuple[Reidentification, JointFeatures]:
    """A linear candidate: re-identification from ``start`` (m poses) on its basis. A half-range
    basis spans ``span_alpha`` (k, n) [rad] (default: alpha_cmd): in k-fold refits every pose's
    command, so a held-out edge pose is not outside its fold's basis (the commands are the plan,
    known before anything is measured). direction: (m, n) each joint's approach direction (read by
    a backlash candidate)."""
    span = alpha_cmd if span_alpha is None else span_alpha
    feats = candidate.basis(span + start.dalpha[None, :])
    return reidentify(start, alpha_cmd, measured, feats, noise=noise, direction=direction), feats


def screen_periods(
    start: Geometry,
    alpha_cmd: npt.NDArray[np.float64],
    measured: npt.NDArray[np.float64],
    noise: npt.NDArray[np.float64],
    groups: npt.NDArray[np.int64],
    scale: float,
    keep: int = PERIOD_KEEP,
    harmonics: tuple[int, ...] = PERIOD_HARMONICS,
) -> list[Candidate]:
    """The ``keep`` periodic candidates (of :data:`PERIOD_COUNTS` × ``harmonics``) with the
    lowest leave-one-target-out score of the ridge fit linearised at ``start`` (the geometric
    calibration): residuals ``(I - H_gg)^-1 r_g`` as in ``folds.press_residuals``, scored by
    :func:`capped_loss` at ``scale``."""
    w = 1.0 / np.asarray(noise, dtype=np.float64)
    pred = forward(start, alpha_cmd, initial=measured)
    r0 = ((measured - pred) * w[None, :]).reshape(-1)
    link = alpha_cmd + start.dalpha[None, :]
    jj = transfer_matrix(start, pred, weighted=True)  # the geometry's columns: the same for every candidate
    scored: list[tuple[float, Candidate]] = []
    for n in PERIOD_COUNTS:
        for h in harmonics:
            c = Candidate(periodic_name(n, h), h, period_count=n)
            a = pose_jacobian(start, pred, c.basis(link)(link), transfer=jj) * w[None, :, None]
            a2 = a.reshape(-1, a.shape[-1])
            ng = a2.shape[1] - start.n_chains * 2 * h
            pen = np.concatenate([np.full(ng, REID_RIDGE_GEOM), np.full(a2.shape[1] - ng, REID_RIDGE_EPS)])
            m_inv = np.linalg.inv(a2.T @ a2 + np.diag(pen))
            e = (r0 - a2 @ (m_inv @ (a2.T @ r0))).reshape(-1, 3)
            out = loo_residuals(a, m_inv, e, groups)
            scored.append((float(np.mean(capped_loss(unweigh(out, w[None, :]), w, scale))), c))
    scored.sort(key=lambda t: t[0])
    return [c for _, c in scored[:keep]]


def linear_prediction(
    reid: Reidentification,
    features: JointFeatures,
    alpha_cmd: npt.NDArray[np.float64],
    initial,
    direction: npt.NDArray[np.float64] | None = None,
) -> npt.NDArray[np.float64]:
    """Where the re-identified model says commands (m, n) [rad] land, approached in ``direction``
    (m, n): (m, 3) [mm, mm, rad]."""
    return joint_error_prediction(reid.geometry, reid.coef, features, alpha_cmd, initial, direction)[1]


def scale_of(residuals: npt.NDArray[np.float64], noise: npt.NDArray[np.float64]) -> float:
    """Robust scale (noise units) of pose residuals (m, 3) [mm, mm, rad]: the cap's unit."""
    return robust_scale(residuals / np.asarray(noise)[None, :])


def mlp_inputs(
    reid: Reidentification,
    feats: JointFeatures,
    alpha_cmd: npt.NDArray[np.float64],
    measured,
    direction: npt.NDArray[np.float64] | None = None,
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """The MLP's training inputs on top of a linear candidate: features at the commanded angle plus
    dalpha (what the re-identification uses; with the approach ``direction`` (m, n) where the basis
    reads it), the joint-offset columns at the model's pose, and that pose (m, 3) [mm, mm, rad] (the
    residual target is measured minus it)."""
    model = reid.geometry
    pred = forward(model, alpha_cmd, initial=measured)
    return feats(alpha_cmd + model.dalpha[None, :], direction), dalpha_transfer(model, pred), pred


__all__ = [
    "BACKLASH_SUFFIX",
    "BACKLASH_TWINS",
    "BASELINE",
    "Candidate",
    "HARMONIC_CANDIDATES",
    "backlash_stands",
    "LOO",
    "MLP",
    "PERIOD_COUNTS",
    "PERIOD_HARMONICS",
    "PERIOD_KEEP",
    "Selection",
    "capped_loss",
    "determined",
    "fit_candidate",
    "linear_name",
    "linear_prediction",
    "mlp_inputs",
    "periodic_name",
    "scale_of",
    "screen_periods",
    "summary",
]
