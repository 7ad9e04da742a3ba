"""Training a residual model on top of a calibrated geometric model (both variants).

The structured variant's capacity is chosen by cross-validation on the measurements alone
(``cross_validation`` runs the candidates of ``selection``): the geometric calibration + IDW, the re-identified geometry with a linear Fourier
joint error of each candidate size, or that plus the MLP. The chosen model is then fitted on every
pose; its predictive σ combines the re-identification's parameter covariance, the residual scatter
and (with the MLP) the ensemble's spread.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from fourrrr.calibration import (
    Reidentification,
)
from fourrrr.calibration.identification import GEOMETRIC_IDW_METHOD
from fourrrr.compensation.residual_mlp import folds as cv_folds
from fourrrr.compensation.residual_mlp import selection as sel
from fourrrr.compensation.residual_mlp.compensator import LearnedCompensator
from fourrrr.compensation.residual_mlp.cross_validation import cross_validate
from fourrrr.compensation.residual_mlp.domain import Support
from fourrrr.compensation.residual_mlp.features import (
    joint_scatter_gain,
    pose_inputs,
)
from fourrrr.compensation.residual_mlp.network import (
    MLPTrainConfig,
    data_hash,
    fit_ensemble,
)
from fourrrr.compensation.residual_mlp.schema import MAX_SUPPORT_POINTS, VARIANTS
from fourrrr.determinism import single_threaded
from fourrrr.errors import ConvergenceWarning, InputError
from fourrrr.measure.campaign import campaign_directions
from fourrrr.measure.design import FIT_POSE_SIGMA
from fourrrr.model import forward
from fourrrr.model.geometry import Geometry
from fourrrr.model.kinematics import alpha_columns, as_batch, home_command


@dataclass
class TrainResult:
    compensator: LearnedCompensator
    loss: float
    reid: Reidentification | None = None
    info: dict = field(default_factory=dict)
    selection: sel.Selection | None = None


def noise_sigma(
    repeatability: npt.ArrayLike | None = None, sigma: npt.ArrayLike | None = None
) -> npt.NDArray[np.float64]:
    """σ per pose DOF the fits weigh rows by: the instrument's (``sigma``, (3,); None: the paper's
    tracker), or the measured repeatability where it is larger, shape (3,) [mm, mm, rad]."""
    s = FIT_POSE_SIGMA.copy() if sigma is None else np.array(sigma, dtype=np.float64)
    if repeatability is None:
        return s
    return np.maximum(s, np.asarray(repeatability, dtype=np.float64))


def _effective_sigma(residuals: npt.NDArray[np.float64], n_params_eff: float) -> npt.NDArray[np.float64]:
    """Per-DOF RMS of a fit's residuals (m, 3), corrected for the parameters it spent: (3,) [mm, mm, rad]."""
    m = len(residuals)
    dof = max(m - n_params_eff / 3.0, 1.0)
    return np.sqrt(np.sum(residuals**2, axis=0) / dof)


@single_threaded
def train(
    geometric_model: Geometry,
    alpha_cmd: npt.ArrayLike,
    measured: npt.ArrayLike,
    config: MLPTrainConfig | None = None,
    *,
    targets: npt.ArrayLike | None = None,
    fallback: Any = None,
    repeatability: npt.ArrayLike | None = None,
    sigma: npt.ArrayLike | None = None,
    approach_cmd: npt.ArrayLike | None = None,
) -> TrainResult:
    """Train a residual model on top of a calibrated geometric model.

    geometric_model: the result of ``calibrate(..., "geometric")`` (ours), of any robot
    (``geometric_model.robot``, n chains); alpha_cmd (m, n) [rad] the commands sent; measured (m, 3)
    [mm, mm, rad] the tracker's poses; targets (m, 3) the poses commanded (default: the nominal
    forward kinematics of alpha_cmd, which is the target when the commands were its nominal inverse
    kinematics); fallback: the compensator outside the data's support and the cross-validation's
    baseline (default: the geometric calibration + IDW of these measurements); repeatability: (3,)
    the measured per-DOF scatter of repeated poses [mm, mm, rad], if any; sigma: the σ (3,) of one
    measured pose of the campaign's instrument (None: the paper's tracker); approach_cmd: (m, n)
    [rad] the command each pose was approached from (None: every pose from the nominal home
    command, the campaign's protocol), which sets each joint's approach direction (a reducer's dead
    band: the cross-validation's ``+backlash`` candidates read it).
    """
    cfg = config or MLPTrainConfig()
    if cfg.variant not in VARIANTS:
        raise InputError(f"variant must be one of {', '.join(VARIANTS)}, got {cfg.variant!r}")
    nc = geometric_model.n_chains
    a, _ = as_batch(alpha_cmd, nc, "alpha_cmd", columns=alpha_columns(nc))
    meas, _ = as_batch(measured, 3, "measured")
    if a.shape[0] != meas.shape[0]:
        raise InputError(f"measured: {meas.shape[0]} rows, alpha_cmd has {a.shape[0]}")
    nominal = Geometry.nominal(geometric_model.robot)
    if targets is None:
        tgt = forward(nominal, a)
    else:
        tgt, _ = as_batch(targets, 3, "targets")
        if tgt.shape[0] != a.shape[0]:
            raise InputError(f"targets: {tgt.shape[0]} rows, alpha_cmd has {a.shape[0]}")
    n_targets = len(np.unique(tgt, axis=0))
    if n_targets > MAX_SUPPORT_POINTS:  # refused now, not by the model file's schema after the training
        raise InputError(
            f"{n_targets:,} distinct targets: a model file's domain lists at most {MAX_SUPPORT_POINTS:,} "
            "(repeat targets, or train on a subset of them)"
        )
    if fallback is None:
        from fourrrr.compensation.calibrate import calibrate

        fallback = calibrate(tgt, a, meas, GEOMETRIC_IDW_METHOD, nominal, drop_outliers=True)
    noise = noise_sigma(repeatability, sigma)
    direction = campaign_directions(a, approach_cmd, home_command(nominal))
    meta: dict[str, Any] = {
        # null: a DOF the instrument does not read (JSON has no infinity)
        "training": {
            **cfg.to_dict(),
            "n_poses": int(a.shape[0]),
            "noise_sigma_mm_mm_rad": [float(v) if np.isfinite(v) else None for v in noise],
            "approach": "every pose from the nominal home command"
            if approach_cmd is None
            else "each pose from its recorded approach command",
        },
        "training_data_sha256": data_hash(a, meas),
    }
    if cfg.variant == "structured":
        return _train_structured(geometric_model, a, meas, tgt, cfg, fallback, noise, meta, direction)
    pred = forward(geometric_model, a, initial=meas)
    params, loss = fit_ensemble("pose", pose_inputs(pred, geometric_model), None, meas - pred, cfg, noise=noise)
    meta["training"]["final_loss"] = loss
    # the fitted networks alone, to read their residual; the model returned is built whole from it
    core = LearnedCompensator(geometric_model, cfg.variant, params, None, meta)
    sigma = _effective_sigma(meas - pred - core.predict_error(pred), 0.0)
    domain = Support.from_targets(tgt, fallback, sigma)
    comp = LearnedCompensator(geometric_model, cfg.variant, params, None, meta, domain=domain, residual_sigma=sigma)
    return TrainResult(comp, loss)


def _train_structured(
    geometric_model, a, meas, tgt, cfg: MLPTrainConfig, fallback, noise, meta, s: npt.NDArray[np.float64]
) -> TrainResult:
    choice = None
    if cfg.select:
        rows = cv_folds.cv_rows(tgt, cfg.seed)
        sub = slice(None) if rows is None else rows
        choice, fits = cross_validate(geometric_model, a[sub], meas[sub], tgt[sub], cfg, noise, fallback, s[sub])
        if rows is not None:
            n_targets = int(cv_folds.target_groups(tgt).max()) + 1
            choice.subsample = {"targets": cv_folds.CV_MAX_TARGETS, "of": n_targets, "seed": cfg.seed}
            choice.rule += (
                f"; scored on a seeded subsample of {cv_folds.CV_MAX_TARGETS} of the {n_targets} targets (each score's"
                " standard error is that of the subsample), the chosen model then fitted on every row"
            )
        meta["training"]["cross_validation"] = choice.to_dict()
        chosen = choice.chosen
        # the MLP sits on the linear candidate its folds were paired with; the baseline keeps the best
        # one without the backlash term for the model file's record (its weight is 0 everywhere)
        if chosen.name in fits:
            linear = chosen
        elif chosen.mlp:
            linear = next(
                c for c in choice.candidates
                if c.name in fits and (c.harmonics, c.period_count, c.backlash)
                == (chosen.harmonics, chosen.period_count, chosen.backlash)
            )  # fmt: skip
        else:
            lin = [c for c in choice.candidates if c.name in fits and not c.backlash]
            linear = min(lin, key=lambda c: choice.scores[c.name]["score"])
        harmonics = linear.harmonics
        if rows is None:
            reid, feats = fits[linear.name]
        else:  # the selection's fits saw the subsample only
            reid, feats = sel.fit_candidate(geometric_model, a, meas, replace(linear, mlp=False), noise, direction=s)
        base = choice.scores.get(sel.BASELINE)
        fallback_sigma = None if base is None else np.asarray(base["rms_mm_mm_rad"])
        use_mlp, learned, wd = chosen.mlp, chosen.name != sel.BASELINE, sel.MLP_WEIGHT_DECAY
    else:
        harmonics, use_mlp, learned, wd = cfg.harmonics, True, True, cfg.weight_decay
        fallback_sigma = None
        reid, feats = sel.fit_candidate(
            geometric_model, a, meas, sel.Candidate(sel.linear_name(harmonics), harmonics), noise
        )
    meta["training"]["reidentification"] = reid.to_dict()
    if not reid.converged:
        warnings.warn(
            f"structured MLP: the joint-error re-identification stopped at its {reid.stop} still moving: its "
            f"geometry and joint-error coefficients are not settled, so the model may leave more error than "
            f"these measurements allow (more poses, or fewer harmonics with --no-select, let it converge)",
            ConvergenceWarning,
            stacklevel=2,
        )
    x, jac, pred = sel.mlp_inputs(reid, feats, a, meas, s)
    run = replace(cfg, weight_decay=wd, harmonics=harmonics)
    if not use_mlp:
        run = replace(run, ensemble=1, epochs=0)  # no MLP: a zero read-out, the linear joint error alone
    params, loss = fit_ensemble(
        "structured", x, jac, meas - pred, run, reid.coef, noise=noise, pose_weights=reid.pose_weights
    )
    meta["training"].update({"final_loss": loss, "mlp": use_mlp, "harmonics_used": harmonics, "basis": feats.to_dict()})
    model = reid.geometry
    # the fitted networks alone, to read their residual; the model returned is built whole from it
    core = LearnedCompensator(model, cfg.variant, params, feats, meta)
    p_eff, covariance = _effective_parameters(reid, noise, model, pred, feats, a, s)
    resid = meas - pred - core.predict_error(pred, s)
    sigma = _effective_sigma(resid, p_eff)
    joint_sigma = None
    if choice is not None and learned:
        # the in-sample scatter, even corrected for the parameters spent, follows the campaign's noise
        # draw and misses the model class's misfit; the cross-validated error at a left-out target has
        # both, so the predictive σ's floor is the larger of the two (paper-no-backlash preset, robots 0-4: the
        # in-sample y scatter was 2.2-3.5 µm against 3.4 µm of scatter at new targets)
        key = sel.MLP if chosen.mlp else chosen.name
        cv = choice.scores[key]
        sigma = np.maximum.reduce([sigma, np.asarray(cv["rms_mm_mm_rad"]), np.asarray(cv["interval_sigma_mm_mm_rad"])])
        joint_sigma = _joint_sigma(resid, joint_scatter_gain(model, meas), p_eff, cv)
    fs = sigma if fallback_sigma is None else fallback_sigma
    comp = LearnedCompensator(
        model,
        cfg.variant,
        params,
        feats,
        meta,
        domain=Support.from_targets(tgt, fallback, fs, learned=learned),
        covariance=covariance,
        residual_sigma=sigma,
        joint_sigma=joint_sigma,
    )
    return TrainResult(comp, loss, reid, selection=choice)


def _joint_sigma(resid: npt.NDArray[np.float64], gain: npt.NDArray[np.float64], p_eff: float, cv: dict) -> float:
    """The joint scatter [rad] behind the x and y residuals (m, 3) [mm, mm, rad], ``gain`` (m, 3) their
    :func:`joint_scatter_gain`: the largest of the in-sample estimate (corrected for the parameters
    spent) and the cross-validation's RMS and interval scales (``cv``, the chosen candidate's score)."""
    # scipy.special's quantile is what scipy.stats.t.ppf computes (the same bytes), without scipy.stats's
    # 0.8 s import in every process that trains
    from scipy.special import stdtrit

    z = resid[:, :2] / gain[:, :2]
    dof = max(z.size - p_eff * 2.0 / 3.0, 1.0)
    scale = max(float(np.sqrt(np.sum(z**2) / dof)), cv["joint_rms_rad"], cv["joint_interval_sigma_rad"])
    # a scale read off residuals is itself uncertain, the more so the heavier the tail (servo slips):
    # the interval about a new move is Student's t with the estimate's effective degrees of freedom,
    # 2 dof / (kurtosis - 1) (Gaussian: kurtosis 3, dof), so σ grows by t's quantile over the normal's
    kurtosis = float(np.mean(z**4) / max(np.mean(z**2) ** 2, 1e-300))
    nu = max(2.0 * dof / max(kurtosis - 1.0, 2.0), 1.0)
    level = 0.5 * (1.0 + math.erf(sel.INTERVAL_K / math.sqrt(2.0)))
    return scale * float(stdtrit(nu, level)) / sel.INTERVAL_K


def _effective_parameters(
    reid: Reidentification, noise, model, pred, feats, a, s
) -> tuple[float, npt.NDArray[np.float64]]:
    """The parameters the data paid for (the trace of the regularised fit's hat matrix) [-], and the
    fit's parameter covariance as the robust (sandwich) estimate, (p, p) in ``reid.covariance``'s units.

    ``reid.covariance`` is s² (AᵀΩA + P)⁻¹ with s the Huber fit's robust scale: right for Gaussian
    noise, too small where servo slips make it heavy-tailed (paper-no-backlash preset robots 0-4: the dense
    grid's noise-free error 2.0 µm RMS per axis against 0.8-1.0 µm predicted). The sandwich
    B⁻¹ (Σ_i g_i g_iᵀ) B⁻¹, g_i pose i's term of the gradient, reads the spread from the residuals
    themselves; a target's repeats are one pose each (their noise is independent)."""
    from fourrrr.calibration.reidentify import pose_jacobian

    j = pose_jacobian(model, pred, feats(a + model.dalpha[None, :], s)) / noise[None, :, None]
    j = j * np.sqrt(reid.pose_weights)[:, None, None]
    j2 = j.reshape(-1, j.shape[-1])
    b_inv = reid.covariance / reid.scale**2
    p_eff = float(np.trace(b_inv @ (j2.T @ j2)))
    r = reid.residuals / noise[None, :] * np.sqrt(reid.pose_weights)[:, None]
    g = np.einsum("mdp,md->mp", j, r)
    rows = j2.shape[0]
    meat = g.T @ g * rows / max(rows - p_eff, 1.0)
    cov = b_inv @ meat @ b_inv
    # symmetric in exact arithmetic; with a poorly conditioned B (a 12-harmonic basis with the backlash
    # column: 128 parameters) rounding left 1e-7 of asymmetry, which the model file's check refuses
    return p_eff, 0.5 * (cov + cov.T)
