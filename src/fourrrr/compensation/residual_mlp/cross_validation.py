"""The structured model's cross-validation run on one campaign (:func:`cross_validate`): every
candidate of ``selection`` fitted on every pose and scored left out, the backlash twins of the best,
and the MLP against its linear model on the same folds (:func:`fold_residuals`). ``training`` fits
the chosen model on every pose."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import numpy.typing as npt

from fourrrr.calibration import (
    EPS_SCALE_RAD,
    CalibrationError,
    Reidentification,
    identifiable_parameters,
    minimum_poses,
)
from fourrrr.calibration.identification import GEOMETRIC_IDW_METHOD
from fourrrr.compensation.idw import IDWCompensator
from fourrrr.compensation.residual_mlp import folds as cv_folds
from fourrrr.compensation.residual_mlp import selection as sel
from fourrrr.compensation.residual_mlp.features import JointFeatures, dalpha_transfer, joint_scatter_gain
from fourrrr.compensation.residual_mlp.grouped import fit_ensembles
from fourrrr.compensation.residual_mlp.network import MLPTrainConfig, ensemble_forward, torch_module
from fourrrr.model import forward
from fourrrr.model.geometry import Geometry
from fourrrr.model.joint_basis import PERIOD_HARMONICS


def cross_validate(
    geometric_model: Geometry,
    a: npt.NDArray[np.float64],
    meas: npt.NDArray[np.float64],
    tgt: npt.NDArray[np.float64],
    cfg: MLPTrainConfig,
    noise: npt.NDArray[np.float64],
    fallback: Any,
    s: npt.NDArray[np.float64],
) -> tuple[sel.Selection, dict[str, tuple[Reidentification, JointFeatures]]]:
    """The cross-validation of ``selection`` on these measurements (each joint approached in the
    direction s (m, n)); also the linear fits on every pose (by candidate name), one of which becomes
    the model."""
    groups = cv_folds.target_groups(tgt)
    weights = 1.0 / noise
    gain = joint_scatter_gain(geometric_model, meas)
    # only the candidates these targets can determine (the capacity follows the pose and chain count)
    n_targets, n_chains = int(groups.max()) + 1, geometric_model.n_chains
    n_geom = identifiable_parameters(tgt, geometric_model.robot)
    supported = sel.supported_harmonics(sel.HARMONIC_CANDIDATES, n_targets, n_geom, n_chains)
    if not supported:
        raise CalibrationError(
            f"{n_targets} targets cannot determine the structured MLP's joint-error fit: even "
            f"{min(sel.HARMONIC_CANDIDATES)} harmonics give {n_geom + 2 * n_chains * min(sel.HARMONIC_CANDIDATES)} "
            f"unknowns for {3 * (n_targets - 1)} equations with a target left out; measure more poses"
        )
    half_range = [sel.Candidate(sel.linear_name(h), h) for h in supported]
    fits = {c.name: sel.fit_candidate(geometric_model, a, meas, c, noise, direction=s) for c in half_range}
    scale = sel.scale_of(fits[half_range[-1].name][0].residuals, noise)
    periodic = sel.screen_periods(
        geometric_model,
        a,
        meas,
        noise,
        groups,
        scale,
        harmonics=sel.supported_harmonics(PERIOD_HARMONICS, n_targets, n_geom, n_chains),
    )
    fits.update({c.name: sel.fit_candidate(geometric_model, a, meas, c, noise, direction=s) for c in periodic})
    candidates = [sel.Candidate(sel.BASELINE), *half_range, *periodic]
    scores: dict[str, dict] = {}
    # a geometric fallback has no interpolation to leave a target out of: no baseline score then
    res = cv_folds.idw_loo_residuals(fallback, a, meas, groups) if isinstance(fallback, IDWCompensator) else None
    if res is not None:
        scores[sel.BASELINE] = sel.summary(res, sel.capped_loss(res, weights, scale), sel.LOO, gain)

    def score(names) -> None:
        for name in names:
            reid, feats = fits[name]
            res = cv_folds.press_residuals(reid, feats, a, meas, noise, groups, s)
            scores[name] = sel.summary(res, sel.capped_loss(res, weights, scale), sel.LOO, gain)

    score(list(fits))
    # the backlash column beside the best smooth bases: a dead band is a step at the angle each joint
    # came from, which the data resolve only where the directions vary (any joint moved both ways)
    held_back: set[str] = set()
    if bool(np.any(np.any(s > 0, axis=0) & np.any(s < 0, axis=0))):
        ranked = sorted((c for c in candidates if c.name in fits), key=lambda c: scores[c.name]["score"])
        # a twin has one unknown more per chain: only where the targets still determine it with one left out
        room = [c for c in ranked if sel.determined(n_geom, n_chains * (2 * c.harmonics + 1), n_targets)]
        twins = {c.name: c.with_backlash() for c in room[: sel.BACKLASH_TWINS]}
        fits.update(
            {t.name: sel.fit_candidate(geometric_model, a, meas, t, noise, direction=s) for t in twins.values()}
        )
        score([t.name for t in twins.values()])
        candidates += list(twins.values())
        # the one-standard-error rule again: the term stands only where it beats its own twin by more
        # than that score's standard error (on the paper-no-backlash preset, a twin scored 5.0 µm
        # against 5.1 and, chosen, left more bias at P1..P8)
        held_back = {t.name for base, t in twins.items() if not sel.backlash_stands(scores[t.name], scores[base])}
    best = min(
        (c for c in candidates if c.name in scores and c.name not in held_back), key=lambda c: scores[c.name]["score"]
    )
    rule = (
        "the lowest leave-one-target-out score; a +backlash candidate only where it beats the same basis without"
        " the term by more than one standard error of that score; the MLP only where it beats its linear model on"
        " the same folds by more than one standard error of the linear model's score, and its leave-one-target-out"
        " score too"
    )
    why = why_chosen(best, held_back)
    out = sel.Selection(best, candidates, scores, 0, rule, why=why, held_back=tuple(sorted(held_back)))
    if best.harmonics == 0:
        return out, fits
    k = cv_folds.fold_count(int(groups.max()) + 1, minimum_poses(tgt, GEOMETRIC_IDW_METHOD, geometric_model.robot))
    if k is None:
        return out, fits
    folds = cv_folds.target_folds(tgt, k, cfg.seed)
    lin_res, mlp_res = fold_residuals(geometric_model, a, meas, tgt, cfg, noise, best, folds, s)
    l_lin, l_mlp = sel.capped_loss(lin_res, weights, scale), sel.capped_loss(mlp_res, weights, scale)
    paired = f"{len(folds)}-fold, paired with {best.name}"
    scores[f"{best.name} ({len(folds)}-fold)"] = sel.summary(lin_res, l_lin, paired, gain)
    scores[sel.MLP] = sel.summary(mlp_res, l_mlp, paired, gain)
    # the one-standard-error rule: the simpler (linear) model stands unless the MLP is better by more
    # than its score's standard error. A paired difference's SE is small whenever the two models
    # are alike (weight decay keeps the MLP near its linear prior), so that test kept MLPs that
    # were 2 % better in cross-validation and worse on P1..P8 (paper-no-backlash preset robots 0, 1)
    mlp_c = replace(best, name=sel.MLP, mlp=True)
    lin_k = replace(best, name=f"{best.name} ({len(folds)}-fold)")
    if sel.mlp_stands(l_lin, l_mlp, scores[best.name]["score"]):
        chosen, why = mlp_c, f"the MLP beat {best.name} on the same folds by more than a standard error"
    else:
        chosen = best
    return sel.Selection(
        chosen, [*candidates, lin_k, mlp_c], scores, len(folds), rule, why=why, held_back=tuple(sorted(held_back))
    ), fits


def why_chosen(best: sel.Candidate, held_back: set[str]) -> str:
    """Why the cross-validation's linear choice ``best`` stands, in a few words."""
    if best.harmonics == 0:
        return "no learned candidate beat geometric + IDW left out: the fallback commands everywhere"
    if best.backlash:
        return "the lowest left-out score; its backlash term beat the same basis by more than a standard error"
    held = f"; {', '.join(sorted(held_back))} held back (within a standard error of its basis)" if held_back else ""
    return "the lowest left-out score" + held


def fold_residuals(
    geometric_model: Geometry,
    a: npt.NDArray[np.float64],
    meas: npt.NDArray[np.float64],
    tgt: npt.NDArray[np.float64],
    cfg: MLPTrainConfig,
    noise: npt.NDArray[np.float64],
    best: sel.Candidate,
    folds: list,
    s: npt.NDArray[np.float64],
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """The held-out residuals (m, 3) [mm, mm, rad] of the linear model ``best`` and of the MLP on top
    of it, each fold fitted from scratch on the other folds (geometric calibration, re-identification,
    the CV ensemble), paired fold by fold."""
    from fourrrr.compensation.calibrate import calibrate

    nominal = Geometry.nominal(geometric_model.robot)
    cv_cfg = replace(cfg, ensemble=sel.CV_ENSEMBLE, weight_decay=sel.MLP_WEIGHT_DECAY, progress=False)
    torch = torch_module()
    lin_res, mlp_res = np.empty_like(meas), np.empty_like(meas)
    from tqdm import tqdm

    from fourrrr.console import bar_disabled

    bar = tqdm(folds, desc="cross-validation", unit="fold", leave=False, disable=bar_disabled(cfg.progress))
    fitted = []  # per fold: its held-out rows, its linear fit on the others
    xs, jacs, targets = [], [], []  # per fold: the MLP's inputs and residual target on its training rows
    for te in bar:
        tr = np.setdiff1d(np.arange(len(meas)), te)
        start = calibrate(tgt[tr], a[tr], meas[tr], "geometric", nominal, drop_outliers=True).geometry
        reid, feats = sel.fit_candidate(start, a[tr], meas[tr], best, noise, span_alpha=a, direction=s[tr])
        lin_res[te] = meas[te] - sel.linear_prediction(reid, feats, a[te], meas[te], s[te])
        x, jac, pred = sel.mlp_inputs(reid, feats, a[tr], meas[tr], s[tr])
        fitted.append((te, reid, feats))
        xs.append(x)
        jacs.append(jac)
        targets.append(meas[tr] - pred)
    # the folds' ensembles stepped as one (grouped.fit_ensembles): each its own fit, in a third of the time
    reids = [f[1] for f in fitted]
    ensembles = fit_ensembles(
        xs, jacs, targets, cv_cfg, [r.coef for r in reids], noise=noise, pose_weights=[r.pose_weights for r in reids]
    )
    for (te, reid, feats), params in zip(fitted, ensembles, strict=True):
        model = reid.geometry
        p = forward(model, a[te], initial=meas[te])
        with torch.no_grad():
            eps = ensemble_forward("structured", params, torch.tensor(feats(a[te] + model.dalpha[None, :], s[te])))
        e = eps.numpy().mean(axis=0) * EPS_SCALE_RAD
        mlp_res[te] = meas[te] - p - np.einsum("nic,nc->ni", dalpha_transfer(model, p), e)
    return lin_res, mlp_res
