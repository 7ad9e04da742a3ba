"""Identification (SPEC §8): planted errors are recovered, identifiability is reported."""

from __future__ import annotations

import numpy as np
import pytest

from fourrrr.calibration import (calibrate, design_blocks, identify, minimum_poses, observability_o1, parameter_scale,
                                 select_poses, stacked_jacobian)
from fourrrr.geometry import N_PARAMS, PARAM_NAMES, Geometry, random_errors
from fourrrr.kinematics import forward, inverse
from fourrrr.measurement import CALIBRATION_PLAN, TEST_POINTS, plan, varied_phi_plan

PLANS = {"phi=0": CALIBRATION_PLAN, "varied-phi": varied_phi_plan()}


def _projector(null_space_scaled: np.ndarray) -> np.ndarray:
    """Orthogonal projector onto the identifiable subspace, in scaled parameters."""
    if null_space_scaled.shape[0] == 0:
        return np.eye(N_PARAMS)
    q, _ = np.linalg.qr(null_space_scaled.T)
    return np.eye(N_PARAMS) - q @ q.T


def _planted(seed: int) -> np.ndarray:
    return random_errors(np.random.default_rng(seed), np.radians(0.05), 0.05)


@pytest.mark.parametrize("plan_name", list(PLANS))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ours_recovers_planted_errors(plan_name, seed):
    """Noise-free measurements from the nonlinear servo model; the identifiable part of the
    planted vector is recovered to 1e-6 relative."""
    targets = PLANS[plan_name]
    nominal = Geometry.nominal()
    alpha = inverse(nominal, targets)
    scale = parameter_scale()
    # The identifiable subspace of the plan's design (nominal model, exactly the planned phi):
    # at phi = 0 the 8 combinations dbeta/dL3 ~ dXO/dYO act only through the settled phi
    # (~1e-3 rad), far below the noise (SPEC §8), and the truncated solve leaves them out.
    a = design_blocks(targets).reshape(-1, N_PARAMS)
    _, s, vt = np.linalg.svd(a)
    proj = _projector(vt[int(np.sum(s > 1e-9 * s[0])):])
    d = (proj @ (_planted(seed) * scale)) / scale
    measured = forward(Geometry.from_errors(d), alpha)
    ident = identify(targets, alpha, measured, "ours")
    err = proj @ ((ident.errors - d) * scale)
    assert np.linalg.norm(err) <= 1e-6 * np.linalg.norm(proj @ (d * scale))
    assert ident.residual_rms.max() < 1e-9


@pytest.mark.parametrize("plan_name", list(PLANS))
def test_paper_recovers_planted_errors_of_its_linear_model(plan_name):
    """The paper's one linear solve is exact for data of its own model, δX = Je δd."""
    targets = PLANS[plan_name]
    nominal = Geometry.nominal()
    alpha = inverse(nominal, targets)
    d = _planted(7)
    measured = targets + (stacked_jacobian(nominal, targets, weighted=False) @ d).reshape(-1, 3)
    ident = identify(targets, alpha, measured, "paper")
    null = ident.identifiability.null_space
    proj = _projector(null)
    assert np.linalg.norm(proj @ (ident.errors - d)) <= 1e-6 * np.linalg.norm(proj @ d)


def test_paper_method_is_only_first_order_on_nonlinear_data():
    """On the nonlinear robot one linear solve leaves second-order residuals that ours removes."""
    targets, nominal = CALIBRATION_PLAN, Geometry.nominal()
    alpha = inverse(nominal, targets)
    measured = forward(Geometry.from_errors(_planted(3)), alpha)
    paper = identify(targets, alpha, measured, "paper")
    ours = identify(targets, alpha, measured, "ours")
    assert paper.residual_rms[:2].max() > 1e-3  # µm-level second-order terms
    # what ours leaves is the planted part in the 8 weakly seen directions: 1000x below the noise
    assert ours.residual_rms[:2].max() < 1e-5


def test_rank_20_at_phi0_and_28_with_phi_varied():
    alpha = inverse(Geometry.nominal(), CALIBRATION_PLAN)
    meas = forward(Geometry.from_errors(_planted(1)), alpha)
    flat = identify(CALIBRATION_PLAN, alpha, meas, "ours").identifiability
    assert flat.rank == 20 and flat.null_space.shape == (8, N_PARAMS)
    assert all(any(k in c for k in ("dbeta", "dL3", "dXO", "dYO")) for c in flat.null_combinations())
    paper = identify(CALIBRATION_PLAN, alpha, meas, "paper").identifiability
    # about the nominal model at exactly phi = 0 every unidentifiable combination lives in the
    # dbeta, dL3, dXO, dYO columns (SPEC §8: dbeta, dL3 indistinguishable from dXO, dYO)
    allowed = np.array([n.split("_")[0] in ("dbeta", "dL3", "dXO", "dYO") for n in PARAM_NAMES])
    assert np.abs(paper.null_space[:, ~allowed]).max() < 1e-9
    assert paper.rank == 20 and 1e4 < paper.condition_number < 1e6  # SPEC: "condition ~1e5"
    varied = varied_phi_plan()
    alpha_v = inverse(Geometry.nominal(), varied)
    full = identify(varied, alpha_v, forward(Geometry.from_errors(_planted(1)), alpha_v), "ours").identifiability
    assert full.rank == 28 and full.null_space.shape[0] == 0
    assert minimum_poses(CALIBRATION_PLAN) == 20 and minimum_poses(varied) == 28


def test_parameter_std_matches_monte_carlo():
    """σ²(JᵀJ)⁻¹ on the identifiable subspace predicts the scatter of repeated identifications."""
    targets = varied_phi_plan()
    nominal = Geometry.nominal()
    alpha = inverse(nominal, targets)
    d = _planted(5)
    clean = forward(Geometry.from_errors(d), alpha)
    rng = np.random.default_rng(0)
    sigma = np.array([1.06e-3, 1.06e-3, np.sqrt(2) * 1.06e-3 / 100.0])
    runs = np.array([identify(targets, alpha, clean + rng.normal(0, 1, clean.shape) * sigma, "ours").errors
                     for _ in range(60)])
    predicted = identify(targets, alpha, clean, "ours").identifiability.std
    ratio = runs.std(axis=0, ddof=1) / predicted
    # 60 samples: the sample std is within ~±25 % of the truth at 3 sigma
    assert np.all((ratio > 0.7) & (ratio < 1.35)), ratio


def test_weighting_matters_for_phi(paper_campaign):
    """Unweighted rows all but ignore φ (SPEC §8): ours fits φ far better than the paper's solve."""
    _, _, m = paper_campaign
    paper = identify(m.targets, m.alpha_cmd, m.measured_poses, "paper")
    ours = identify(m.targets, m.alpha_cmd, m.measured_poses, "ours")
    assert ours.residual_rms[2] < 0.8 * paper.residual_rms[2]


def test_calibrate_methods_and_their_compensators(paper_campaign):
    _, _, m = paper_campaign
    for method, kind in (("paper", "geometric+idw"), ("geometric", "geometric"), ("geometric+idw", "geometric+idw")):
        comp, ident = calibrate(m.targets, m.alpha_cmd, m.measured_poses, method)
        assert comp.kind == kind
        assert comp.command(TEST_POINTS).shape == (8, 4)
    with pytest.raises(ValueError, match="method must be one of"):
        calibrate(m.targets, m.alpha_cmd, m.measured_poses, "magic")


def test_report_names_rank_and_parameters(paper_campaign):
    _, _, m = paper_campaign
    text = identify(m.targets, m.alpha_cmd, m.measured_poses, "ours").report()
    assert "rank 20 of 28" in text and "unidentifiable combinations (8)" in text
    for name in PARAM_NAMES:
        assert name in text


def test_d_optimal_plan_beats_checkerboard_at_same_budget():
    g = np.linspace(-60, 60, 13)
    cand = np.array([[x, y, np.radians(p)] for p in (-2, 0, 2) for y in g for x in g])
    chosen = select_poses(cand, 48)
    assert chosen.shape == (48, 3) and len({tuple(r) for r in chosen}) == 48
    assert np.array_equal(chosen, select_poses(cand, 48))  # deterministic

    def logdet(p):
        a = design_blocks(p).reshape(-1, N_PARAMS)
        return np.linalg.slogdet(a.T @ a)[1]

    assert logdet(chosen) > logdet(varied_phi_plan())
    assert np.array_equal(plan("optimal48"), plan("optimal48"))
    a = design_blocks(chosen).reshape(-1, N_PARAMS)
    assert observability_o1(a, 48) > 0
