"""The cross-validation's identities (``compensation.residual_mlp.selection``): leave-one-target-out
residuals of a ridge fit from its hat matrix, batched or per target, against brute-force refits."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from fourrrr.compensation.residual_mlp import folds
from fourrrr.compensation.residual_mlp import selection as sel


def _refit_loo(a, pen, r, groups):
    """Brute force: the ridge fit refitted without each target, its residual at that target."""
    out = np.empty_like(r)
    for g in np.unique(groups):
        keep = groups != g
        ak, rk = a[keep].reshape(-1, a.shape[-1]), r[keep].reshape(-1)
        x = np.linalg.solve(ak.T @ ak + pen, ak.T @ rk)
        out[groups == g] = r[groups == g] - np.einsum("mip,p->mi", a[groups == g], x)
    return out


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.integers(6, 20), st.integers(1, 3), st.integers(1, 6), st.booleans())
def test_loo_residuals_are_the_refits(seed, n_targets, repeats, p, ragged):
    rng = np.random.default_rng(seed)
    groups = np.repeat(np.arange(n_targets), repeats)
    if ragged:  # one target measured once more: the per-target path
        groups = np.append(groups, 0)
    rng.shuffle(groups)
    a = rng.normal(size=(len(groups), 3, p))
    r = rng.normal(size=(len(groups), 3))
    pen = np.diag(rng.uniform(0.1, 2.0, p))
    a2, r2 = a.reshape(-1, p), r.reshape(-1)
    m_inv = np.linalg.inv(a2.T @ a2 + pen)
    e = r - np.einsum("mip,p->mi", a, m_inv @ (a2.T @ r2))
    want = _refit_loo(a, pen, r, groups)
    np.testing.assert_allclose(folds.loo_residuals(a, m_inv, e, groups), want, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(folds.loo_residuals(a, m_inv, e, groups, batched=False), want, rtol=1e-7, atol=1e-9)


def test_the_mlp_must_also_beat_the_linear_model_left_out():
    """The paired k-fold rule alone keeps an MLP that repairs its linear twin's handicap (a fifth of
    the poses short); :func:`sel.mlp_stands` also asks it to beat the full linear model's
    leave-one-target-out score. The numbers of the case that showed it: linear twin 25.1 ± 4.2,
    MLP 16.1, the linear model left out 10.5."""
    rng = np.random.default_rng(0)
    l_lin = 25.1 + 4.2 * np.sqrt(48) * rng.standard_normal(48) / 3
    l_mlp = l_lin - 9.0
    assert sel.mlp_stands(l_lin, l_mlp, full_score=30.0)
    assert not sel.mlp_stands(l_lin, l_mlp, full_score=10.5)
    assert not sel.mlp_stands(l_lin, l_lin - 1e-3, full_score=30.0)  # within a standard error


def test_a_plan_on_which_the_paired_rule_kept_a_harmful_mlp():
    """Paper preset robot 1, noise seed 0, measured on the paper grid's 48 positions with φ chosen
    D-optimal per position (``tests/data/grid_dopt_phi48.csv``). The paired 5-fold rule alone kept
    the MLP there, whose bias at P1..P8 was 5.8 µm against the fit floor's 2.8; now the periodic
    linear model stands and its bias is within 1.5× the floor's (the floor: the true model class
    fitted to the same measurements)."""
    from pathlib import Path

    import pytest

    pytest.importorskip("torch")
    from fourrrr.compensation.registry import FitContext, fit_methods
    from fourrrr.compensation.residual_mlp import MLPTrainConfig
    from fourrrr.evaluation.floor import fit_floor, noise_free_copy, score
    from fourrrr.measure import TEST_POINTS, LaserTracker, read_targets_csv, run_campaign
    from fourrrr.robots.presets import make_robot

    plan = read_targets_csv(Path(__file__).parent / "data" / "grid_dopt_phi48.csv")
    sim = make_robot("paper", seed=0, robot_seed=1)
    m = run_campaign(sim, LaserTracker(seed=[0, 1]), plan, progress=False)
    comps = fit_methods(FitContext(m, {"structured": MLPTrainConfig(variant="structured", seed=0)}))
    comp = comps["mlp-structured"]
    cv = comp.meta["training"]["cross_validation"]
    assert cv["chosen"].startswith("periodic-"), cv["chosen"]
    quiet = noise_free_copy(sim)
    floor = fit_floor(comps["geometric"].geometry, m.alpha_cmd, m.measured_poses, sim.nongeometric)
    b_model = score(sim, comp, TEST_POINTS, 0, 1, noise_free=quiet).rms_um("bias")
    b_floor = score(sim, floor, TEST_POINTS, 0, 1, noise_free=quiet).rms_um("bias")
    assert b_model <= 1.5 * b_floor, (b_model, b_floor)
