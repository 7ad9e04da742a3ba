"""Identification (SPEC §8): planted errors are recovered, identifiability is reported."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fourrrr.calibration import (
    COMPENSATION_METHODS,
    CalibrationError,
    OutlierError,
    identifiability,
    identify,
    identify_screened,
    minimum_poses,
    outlier_threshold,
    outliers,
    pose_count,
    screen_outliers,
    screened,
    stacked_jacobian,
)
from fourrrr.calibration import identification as calibration
from fourrrr.compensation import calibrate
from fourrrr.measure import (
    CALIBRATION_PLAN,
    RANK_RTOL_WEIGHTED,
    TEST_POINTS,
    LaserTracker,
    Measurements,
    design_blocks,
    observability_o1,
    parameter_scale,
    plan,
    run_campaign,
    select_poses,
    varied_phi_plan,
)
from fourrrr.model import forward, inverse
from fourrrr.model.geometry import Geometry, random_errors

PAPER_ROBOT = Geometry.nominal()
N_PARAMS, PARAM_NAMES = PAPER_ROBOT.n_params, PAPER_ROBOT.param_names
PLANS = {"phi=0": CALIBRATION_PLAN, "varied-phi": varied_phi_plan()}


def _projector(null_space_scaled: np.ndarray) -> np.ndarray:
    """Orthogonal projector onto the identifiable subspace, in scaled parameters."""
    n_params = null_space_scaled.shape[1]
    if null_space_scaled.shape[0] == 0:
        return np.eye(n_params)
    q, _ = np.linalg.qr(null_space_scaled.T)
    return np.eye(n_params) - q @ q.T


def _planted(seed: int) -> np.ndarray:
    return random_errors(np.random.default_rng(seed), np.radians(0.05), 0.05, PAPER_ROBOT.n_chains)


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
    proj = _projector(vt[int(np.sum(s > 1e-9 * s[0])) :])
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
    runs = np.array(
        [identify(targets, alpha, clean + rng.normal(0, 1, clean.shape) * sigma, "ours").errors for _ in range(60)]
    )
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
        comp = calibrate(m.targets, m.alpha_cmd, m.measured_poses, method)
        # the compensator is built with the identification it came from (the IDW one: its base's)
        assert comp.identification is not None and comp.identification.geometry == comp.geometry
        assert comp.identification.method == COMPENSATION_METHODS[method][0]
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


def _integrated_criterion(poses, cand_blocks_of, w, prior):
    """Brute force: the mean over bases of tr(W (AᵀA + P)⁻¹), A the plan's stacked blocks."""
    total = 0.0
    for blocks, wb in zip(cand_blocks_of(poses), w, strict=True):
        a = blocks.reshape(-1, blocks.shape[-1])
        total += float(np.trace(wb @ np.linalg.inv(a.T @ a + np.diag(prior))))
    return total / len(w)


def _region(cand, model, counts):
    from fourrrr.measure.design import DESIGN_RIDGE_COEF, DESIGN_RIDGE_GEOM, period_blocks

    region = period_blocks(cand, model, counts)
    xy = region[:, :, :2, :].reshape(region.shape[0], -1, region.shape[-1])
    w = np.einsum("bri,brj->bij", xy, xy) / len(cand)
    n_geo = 7 * model.n_chains
    prior = np.concatenate([np.full(n_geo, DESIGN_RIDGE_GEOM), np.full(region.shape[-1] - n_geo, DESIGN_RIDGE_COEF)])
    return w, prior


def test_optimal48_is_i_optimal_over_reducer_periods():
    """optimal48 has the lowest mean variance of the predicted x, y error over its candidate square
    (13 × 13 at φ = -2°, 0, +2°), averaged over every reducer period 360°/N the learned model looks
    for: lower than the paper's grid (whose φ = 0 leaves 8 directions to the prior), the varied-φ
    checkerboard and the D-optimal plan for the geometry and a 6-harmonic joint error (optimal48
    before); and it still sees all 28 geometric parameters (φ varied)."""
    from fourrrr.measure.design import period_blocks
    from fourrrr.model.joint_basis import PERIOD_COUNTS

    model = Geometry.nominal()
    g = np.linspace(-60, 60, 13)
    cand = np.array([[x, y, np.radians(p)] for p in (-2, 0, 2) for y in g for x in g])
    w, prior = _region(cand, model, PERIOD_COUNTS)

    def crit(poses):
        return _integrated_criterion(poses, lambda q: period_blocks(q, model, PERIOD_COUNTS), w, prior)

    ours = crit(plan("optimal48"))
    others = [crit(p) for p in (plan("paper48"), plan("varied-phi"), select_poses(cand, 48, joint_harmonics=6))]
    assert all(ours < 0.99 * c for c in others), (ours, others)  # 0.694 against 3870, 0.703, 0.717
    a = design_blocks(plan("optimal48")).reshape(-1, N_PARAMS)
    assert np.linalg.matrix_rank(a, tol=RANK_RTOL_WEIGHTED * np.linalg.norm(a, 2)) == N_PARAMS


@settings(max_examples=8, deadline=None)
@given(st.integers(0, 10_000))
def test_the_integrated_greedy_takes_the_best_step(seed):
    """Each pose :func:`select_poses_integrated` adds is the candidate whose addition lowers the
    brute-force criterion most (the Woodbury update is exact)."""
    from fourrrr.measure import select_poses_integrated
    from fourrrr.measure.design import period_blocks

    model = Geometry.nominal()
    rng = np.random.default_rng(seed)
    cand = np.column_stack([rng.uniform(-60, 60, (24, 2)), np.radians(rng.uniform(-2, 2, 24))])
    counts = (12, 24)
    w, prior = _region(cand, model, counts)
    chosen = select_poses_integrated(cand, 3, model, counts)
    for step in range(3):
        before = chosen[:step]
        taken = {tuple(r) for r in before}  # a pose is chosen once
        scores = [
            np.inf
            if tuple(c) in taken
            else _integrated_criterion(
                np.vstack([before, c[None]]), lambda q: period_blocks(q, model, counts), w, prior
            )
            for c in cand
        ]
        assert np.array_equal(chosen[step], cand[int(np.argmin(scores))])


def test_the_design_prior_is_the_fits_ridge():
    from fourrrr.calibration.reidentify import REID_RIDGE_EPS, REID_RIDGE_GEOM
    from fourrrr.measure.design import DESIGN_RIDGE_COEF, DESIGN_RIDGE_GEOM

    assert (DESIGN_RIDGE_GEOM, DESIGN_RIDGE_COEF) == (REID_RIDGE_GEOM, REID_RIDGE_EPS)


# --- issue 12: silent wrong results (outliers, non-convergence, pose counts) and memory -------------


def _with_outlier(m: Measurements, row: int, column: str, mm: float) -> Measurements:
    """``m`` with ``mm`` added to one tracker coordinate (m1x, m1y, m2x, m2y) of one row."""
    pts = {"m1": m.m1.copy(), "m2": m.m2.copy()}
    pts[column[:2]][row, "xy".index(column[2])] += mm
    return Measurements(m.targets, m.alpha_cmd, pts["m1"], pts["m2"])


def _args(m: Measurements):
    return m.targets, m.alpha_cmd, m.measured_poses


@pytest.mark.parametrize(
    "row, column, mm",
    [(16, "m1x", 10.0), (16, "m1x", 1.0), (0, "m1y", -1.0), (47, "m1x", -1.0), (30, "m2y", 10.0), (30, "m2y", 2.0)],
)
def test_planted_outlier_is_refused_naming_its_row(paper_campaign, row, column, mm):
    """One wrong tracker coordinate: 1 mm is ~16 times the embedded robot's unmodelled residual
    (~60 µm after the geometric fit; the bound: 11 times it); the row is named, with its error."""
    bad = _with_outlier(paper_campaign[2], row, column, mm)
    for method in ("paper", "geometric", "geometric+idw"):
        with pytest.raises(OutlierError, match=rf"row {row + 1} \(") as exc:
            calibrate(*_args(bad), method, points=(bad.m1, bad.m2))
        sc = exc.value.screen
        assert sc.dropped == (row,)
        # what the fit of the other rows predicts is off by the planted error, to the robot's
        # unmodelled residual there (< 0.2 mm on this robot)
        off = np.hypot(*sc.residuals[row, :2]) if column != "m2y" else abs(sc.residuals[row, 2]) * 100.0
        assert abs(off - abs(mm)) < 0.2


def test_two_gross_outliers_do_not_mask_each_other(paper_campaign):
    bad = _with_outlier(_with_outlier(paper_campaign[2], 5, "m1x", 10.0), 40, "m1y", -10.0)
    with pytest.raises(OutlierError, match=r"row 6 .*row 41 ") as exc:
        calibrate(*_args(bad), "geometric")
    assert exc.value.screen.dropped == (5, 40)


def test_point_distance_catches_what_the_pose_cannot(paper_campaign):
    """At phi = 0 an error along O1'O2' (m2x) leaves the pose unchanged; the two points of one row
    are then not the platform's 100 mm apart, 10 µm beyond the 1.5 µm tracker noise is seen."""
    bad = _with_outlier(paper_campaign[2], 12, "m2x", 0.02)
    assert screen_outliers(*_args(bad)).dropped == ()  # the pose cannot tell
    sc = screen_outliers(*_args(bad), points=(bad.m1, bad.m2))
    assert sc.dropped == (12,) and abs(sc.distance_offset[12] - 0.02) < 5e-3  # 3 × the 1.5 µm noise


def test_drop_outliers_fits_exactly_the_clean_rows(paper_campaign):
    m = paper_campaign[2]
    bad = _with_outlier(m, 16, "m1x", 10.0)
    keep = np.arange(len(m)) != 16
    clean = m.subset(keep)
    for method in ("paper", "geometric", "geometric+idw"):
        comp = calibrate(*_args(bad), method, drop_outliers=True)
        ident = comp.identification
        ref_comp = calibrate(*_args(clean), method)
        ref = ref_comp.identification
        assert ident.screen.dropped == (16,) and ref.screen.dropped == ()
        assert np.array_equal(ident.errors, ref.errors)
        assert np.array_equal(comp.command(TEST_POINTS), ref_comp.command(TEST_POINTS))
        assert "outliers dropped (1 of 48 rows" in ident.report(bad.targets) and "row 17 (" in ident.report(bad.targets)


@pytest.mark.parametrize("robot_seed", range(5))
def test_clean_campaigns_flag_no_row(robot_seed):
    """Clean 48-pose campaigns of drawn robots (their unmodelled errors: 50-190 µm after the fit,
    50-180 times the tracker noise) pass the test, with room: on the paper's grid even the Gaussian
    Bonferroni bound alone (the bound without its margin for unmodelled errors) holds."""
    from fourrrr.robots.presets import make_robot

    robot = make_robot("paper", backend="analytic", seed=robot_seed, robot_seed=robot_seed)
    m = run_campaign(robot, LaserTracker(seed=[robot_seed, 1]), CALIBRATION_PLAN, progress=False)
    sc = screen_outliers(*_args(m), points=(m.m1, m.m2))
    assert sc.dropped == ()
    assert max(sc.score.max(), sc.distance_score.max()) < sc.threshold / outliers.OUTLIER_MARGIN
    assert np.all(sc.scale[:2] > 30 * outliers.POSE_SIGMA[:2])  # the robust scale took in the unmodelled errors


def test_outlier_threshold_is_bonferroni_with_margin():
    from scipy.stats import norm

    for n in (20, 48, 10_000, 1_000_000):
        assert outlier_threshold(n) == pytest.approx(2.5 * norm.isf(1e-3 / (6 * n)), rel=1e-12)


def test_non_converged_fit_is_an_error_not_a_result(paper_campaign, monkeypatch):
    m = paper_campaign[2]
    monkeypatch.setattr(screened, "MAX_ITER", 3)  # the fit needs 8 here
    with pytest.raises(CalibrationError, match="did not converge in 3 iterations"):
        calibrate(*_args(m), "geometric")
    with pytest.raises(CalibrationError, match=r"method 'ours'.*did not converge in 1 iterations.*last parameter step"):
        identify(*_args(m), "ours", max_iter=1)


@pytest.mark.parametrize("n, plan_name", [(19, "paper48"), (1, "paper48"), (27, "varied-phi")])
def test_too_few_poses_are_refused(n, plan_name):
    targets = plan(plan_name)[:n]
    alpha = inverse(Geometry.nominal(), targets)
    measured = forward(Geometry.from_errors(_planted(0)), alpha)
    need = 20 if plan_name == "paper48" else 28
    with pytest.raises(CalibrationError, match=rf"{n} poses?, fewer than the {need} identifiable"):
        calibrate(targets, alpha, measured, "geometric")
    assert minimum_poses(targets, "geometric") == need
    with pytest.raises(ValueError, match="method must be one of"):
        minimum_poses(targets, "magic")


def test_economy_svd_equals_full_svd_on_48_poses(paper_campaign, monkeypatch):
    """Up to FULL_SVD_MAX_ROWS the full SVD is kept (bit for bit as before); the economy one that
    larger campaigns get gives the same identification to rounding: the two factorisations differ by
    a few ulps, which a least-squares solution amplifies by up to κ² (κ the kept condition number,
    829 here: Golub & Van Loan's bound), 1.5e-10 relative. Seen: 6.7e-13 to 1.05e-12 by numpy build."""
    m = paper_campaign[2]
    full = identify(*_args(m), "ours")
    monkeypatch.setattr(identifiability, "FULL_SVD_MAX_ROWS", 0)
    econ = identify(*_args(m), "ours")
    rel = lambda a, b: np.linalg.norm(a - b) / np.linalg.norm(b)  # noqa: E731
    kappa = full.identifiability.condition_number
    assert 100 < kappa < 1e4  # the plan's conditioning, which sets the bound
    assert rel(econ.errors, full.errors) < kappa**2 * np.finfo(np.float64).eps
    assert rel(econ.identifiability.singular_values, full.identifiability.singular_values) < 1e-12
    assert rel(econ.identifiability.std, full.identifiability.std) < 1e-12
    p = lambda v: v.T @ v  # noqa: E731  projector onto the unidentifiable directions (sign-free)
    assert np.abs(p(econ.identifiability.null_space) - p(full.identifiability.null_space)).max() < 1e-9


def test_identify_memory_is_linear_in_the_poses():
    """3,000 poses: the full SVD's u alone was 9,000² doubles (648 MB, 216 kB per pose); the economy
    fit's arrays peak at 4.8 kB per pose (1,000 to 6,000 poses alike)."""
    import tracemalloc

    rng = np.random.default_rng(1)
    n = 3000
    targets = np.column_stack([rng.uniform(-60, 60, n), rng.uniform(-60, 60, n), np.zeros(n)])
    alpha = inverse(Geometry.nominal(), targets)
    sigma = np.array([1.048e-3, 1.071e-3, np.sqrt(2) * 1.071e-3 / 100.0])  # the tracker's, SPEC §6
    measured = forward(Geometry.from_errors(_planted(2)), alpha) + rng.normal(0, 1, (n, 3)) * sigma
    tracemalloc.start()
    try:
        ident = identify(targets, alpha, measured, "ours")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert ident.identifiability.rank == 20
    assert peak < 10e3 * n, f"{peak / 1e6:.0f} MB"


def test_a_failing_gesdd_falls_back_to_gesvd(paper_campaign, monkeypatch):
    """LAPACK's divide-and-conquer SVD can fail to converge on a finite matrix (met: the fit of a
    48-pose campaign holding a 1 mm outlier; the CLI said only "SVD did not converge"). The fit
    then takes the QR-iteration driver, to the same identification."""
    m = paper_campaign[2]
    ref = identify(*_args(m), "ours")
    real, calls = np.linalg.svd, []

    def flaky(a, *args, **kw):
        calls.append(a.shape)
        if len(calls) == 3:  # the third iteration's SVD fails
            raise np.linalg.LinAlgError("SVD did not converge")
        return real(a, *args, **kw)

    monkeypatch.setattr(np.linalg, "svd", flaky)
    got = identify(*_args(m), "ours")
    assert len(calls) > 3
    assert np.linalg.norm(got.errors - ref.errors) < 1e-9 * np.linalg.norm(ref.errors)


# --- issue 14: identification of any n-RRR (7n parameters) ---------------------------------------

ROBOTS = ("3rrr-120", "4rrr-asym")
ROBOT_PLANS = {"phi=0": "paper48", "varied-phi": "varied-phi"}


def _robot(name):
    from fourrrr.model.description import shipped_robot

    desc = shipped_robot(name)
    return desc, Geometry.nominal(desc)


def _merge_directions(desc) -> np.ndarray:
    """The 2n parameter directions that a plan at phi = 0 cannot see (SPEC §8), (2n, 7n) [rad, mm]:
    at a fixed orientation, moving C_n in the platform (dL3_n radially, dbeta_n tangentially, r_n dbeta_n
    mm) moves it in the base frame by a fixed vector; shifting O_n (dXO_n, dYO_n) by the same vector
    leaves the chain as it was."""
    from fourrrr.model.geometry import I_DBETA, I_DL3, I_DXO, I_DYO, PARAMS_PER_CHAIN

    out = np.zeros((2 * desc.n_chains, desc.n_params))
    for c, (b, r) in enumerate(zip(desc.angle, desc.radius, strict=True)):
        o = c * PARAMS_PER_CHAIN
        out[2 * c, [o + I_DL3, o + I_DXO, o + I_DYO]] = 1.0, np.cos(b), np.sin(b)
        out[2 * c + 1, [o + I_DBETA, o + I_DXO, o + I_DYO]] = 1.0, -r * np.sin(b), r * np.cos(b)
    return out


@pytest.mark.parametrize("name", ["paper-4rrr", *ROBOTS])
def test_rank_5n_at_one_orientation_7n_with_phi_varied_per_robot(name):
    """Measured on each robot's 48-pose plans, for both identifications: rank 5n at phi = 0, the 2n
    missing directions exactly each chain's dbeta, dL3 merged with its dXO, dYO; 7n with phi varied."""
    desc, nominal = _robot(name)
    n = desc.n_chains
    flat, varied = plan("paper48", robot=desc), plan("varied-phi", robot=desc)
    merge = _merge_directions(desc)
    for weighted in (False, True):
        a = stacked_jacobian(nominal, flat, weighted)
        assert np.abs(a @ merge.T).max() < 1e-12 * np.abs(a).max()  # unseen at phi = 0 ...
        a_v = stacked_jacobian(nominal, varied, weighted)
        assert np.abs(a_v @ merge.T).max() > 1e-3 * np.abs(a_v).max()  # ... seen with phi varied
    for method in calibration.IDENTIFICATION_METHODS:
        idf = pose_count.plan_identifiability(flat, desc, method)
        assert idf.rank == 5 * n and idf.null_space.shape == (2 * n, 7 * n) and idf.names == nominal.param_names
        # its null space is the span of the merge directions: stacking them adds no dimension
        assert np.linalg.matrix_rank(np.vstack([idf.null_space, merge]), tol=1e-6) == 2 * n
        assert pose_count.plan_identifiability(varied, desc, method).rank == 7 * n
    assert pose_count.identifiable_parameters(flat, desc) == 5 * n == minimum_poses(flat, robot=desc)
    assert pose_count.identifiable_parameters(varied, nominal) == 7 * n == minimum_poses(varied, robot=nominal)


def _identify_robot(name, plan_name, d, tracker):
    """A campaign of the noise-free analytic robot (errors d, no non-geometric errors) on the named plan,
    measured by ``tracker``, identified by method "ours". Returns (identification, projector onto the
    plan's identifiable subspace in scaled parameters, scale)."""
    from fourrrr.model.nongeometric import NonGeometric
    from fourrrr.robots.analytic import AnalyticRobot

    desc, nominal = _robot(name)
    targets = plan(plan_name, robot=desc)
    robot = AnalyticRobot(Geometry.from_errors(d, desc), NonGeometric.off(), seed=0)
    m = run_campaign(robot, tracker, targets, progress=False)
    assert m.alpha_cmd.shape == (48, desc.n_chains)
    ident = identify(m.targets, m.alpha_cmd, m.measured_poses, "ours", nominal=nominal)
    a = design_blocks(targets, nominal).reshape(-1, desc.n_params)
    _, s, vt = np.linalg.svd(a)
    return ident, _projector(vt[int(np.sum(s > 1e-9 * s[0])) :]), parameter_scale(desc.n_chains)


def _planted_of(name, seed):
    return random_errors(np.random.default_rng(seed), np.radians(0.05), 0.05, _robot(name)[0].n_chains)


@pytest.mark.parametrize("plan_name", list(ROBOT_PLANS.values()))
@pytest.mark.parametrize("name", ROBOTS)
def test_ours_recovers_planted_errors_of_any_robot_noise_free(name, plan_name):
    """Noise-free: with phi varied every planted parameter comes back to 1e-9 relative (measured
    ~1e-10); at phi = 0 the part of a planted vector in the identifiable subspace comes back to 1e-5
    relative (measured <= 1.5e-6: the 2n merged directions are seen only through the settled phi,
    s ~ 1e-6 s_max, and the rank cut drops them, so the truncated solve's subspace is the nominal
    design's to that much)."""
    for seed in (0, 1):
        planted = _planted_of(name, seed)
        ident, proj, scale = _identify_robot(name, plan_name, planted, LaserTracker.ideal())
        n = ident.geometry.n_chains
        if plan_name == "varied-phi":
            assert ident.identifiability.rank == 7 * n
            assert np.linalg.norm((ident.errors - planted) * scale) <= 1e-9 * np.linalg.norm(planted * scale)
        else:
            assert ident.identifiability.rank == 5 * n
            d = (proj @ (planted * scale)) / scale  # its identifiable part only
            ident, proj, scale = _identify_robot(name, plan_name, d, LaserTracker.ideal())
            assert np.linalg.norm(proj @ ((ident.errors - d) * scale)) <= 1e-5 * np.linalg.norm(proj @ (d * scale))
        assert ident.residual_rms.max() < 1e-9
        assert ident.geometry.robot == _robot(name)[0]


@pytest.mark.parametrize("plan_name", list(ROBOT_PLANS.values()))
@pytest.mark.parametrize("name", ROBOTS)
def test_ours_recovers_planted_errors_of_any_robot_with_tracker_noise(name, plan_name):
    """With the tracker's noise (SPEC §6) and the whole planted vector: on the identifiable subspace
    the error is what the noise allows. Each component within 5 of the identification's own standard
    deviations (measured: at most 3.0), and the error's squared Mahalanobis norm in the plan's
    information matrix a chi-square of rank degrees of freedom, below its 1e-6 quantile (measured:
    11-28 for ranks 15-28, as a chi-square's mean says). At phi = 0
    the planted unidentifiable part leaks in through the settled phi, at most 0.03 σ (measured)."""
    from scipy.stats import chi2

    for seed in (0, 1):
        planted = _planted_of(name, seed)
        ident, proj, scale = _identify_robot(name, plan_name, planted, LaserTracker(seed=[seed, 14]))
        idf = ident.identifiability
        err = proj @ ((ident.errors - planted) * scale)  # scaled [mm]
        assert np.all(np.abs(err / scale) <= 5 * idf.std + 1e-15), np.max(np.abs(err / scale) / idf.std)
        # information of the plan's identifiable directions (noise-weighted, scaled): s_i² along v_i
        a = design_blocks(plan(plan_name, robot=ident.geometry.robot), ident.geometry.nominal_of())
        _, s, vt = np.linalg.svd(a.reshape(-1, ident.geometry.n_params))
        r = idf.rank
        mahalanobis2 = float(np.sum((s[:r] * (vt[:r] @ err)) ** 2))
        assert mahalanobis2 < chi2.isf(1e-6, r), (mahalanobis2, r)


@pytest.mark.parametrize("plan_name", list(ROBOT_PLANS.values()))
@pytest.mark.parametrize("name", ROBOTS)
def test_paper_method_recovers_planted_errors_of_its_linear_model_any_robot(name, plan_name):
    """The paper's unweighted one-step solve on any robot: exact for data of its own model δX = Je δd."""
    desc, nominal = _robot(name)
    targets = plan(plan_name, robot=desc)
    alpha = inverse(nominal, targets)
    d = _planted_of(name, 7)
    measured = targets + (stacked_jacobian(nominal, targets, weighted=False) @ d).reshape(-1, 3)
    ident = identify(targets, alpha, measured, "paper", nominal=nominal)
    assert ident.identifiability.rank == (5 if plan_name == "paper48" else 7) * desc.n_chains
    proj = _projector(ident.identifiability.null_space)
    assert np.linalg.norm(proj @ (ident.errors - d)) <= 1e-6 * np.linalg.norm(proj @ d)


def test_report_of_a_3rrr_names_its_21_parameters():
    desc, nominal = _robot("3rrr-120")
    targets = plan("paper48", robot=desc)
    alpha = inverse(nominal, targets)
    measured = forward(Geometry.from_errors(_planted_of("3rrr-120", 3), desc), alpha)
    text = identify(targets, alpha, measured, "ours", nominal=nominal).report()
    assert "rank 15 of 21" in text and "unidentifiable combinations (6)" in text
    assert all(name in text for name in nominal.param_names) and "_4" not in text


def test_commands_of_another_robot_are_refused_naming_the_columns():
    desc, nominal = _robot("3rrr-120")
    targets = plan("paper48", robot=desc)
    alpha4 = inverse(Geometry.nominal(), targets)  # the paper's 4RRR's commands
    with pytest.raises(ValueError, match=r"alpha_cmd: expected shape \(m, 3\).*'3rrr-120'.*alpha3"):
        identify(targets, alpha4, targets, "ours", nominal=nominal)
    with pytest.raises(ValueError, match=r"expected shape \(m, 3\)"):
        screen_outliers(targets, alpha4, targets, nominal=nominal)


@pytest.mark.parametrize("name", ROBOTS)
def test_too_few_poses_of_another_robot(name):
    desc, nominal = _robot(name)
    n = desc.n_chains
    flat = plan("paper48", robot=desc)
    alpha = inverse(nominal, flat)
    with pytest.raises(CalibrationError, match=rf"{5 * n - 1} poses, fewer than the {5 * n} identifiable"):
        pose_count.check_pose_count(flat[: 5 * n - 1], "geometric", desc)
    pose_count.check_pose_count(flat[: 5 * n], "geometric", desc)
    with pytest.raises(CalibrationError, match=rf"fewer than the {5 * n} identifiable"):
        screen_outliers(flat[: 5 * n - 1], alpha[: 5 * n - 1], flat[: 5 * n - 1], nominal=nominal)


@pytest.mark.parametrize("name", ROBOTS)
def test_outlier_test_of_another_robot(name):
    """A clean campaign of the robot's 'paper' preset (its drawn errors, transmission errors of the
    paper's size) passes the outlier test; a 1 mm error of one tracker coordinate is named."""
    from fourrrr.robots.presets import make_robot

    desc, nominal = _robot(name)
    robot = make_robot("paper", backend="analytic", seed=0, robot=desc)
    m = run_campaign(robot, LaserTracker(seed=[0, 1]), plan("paper48", robot=desc), progress=False)
    sc = screen_outliers(*_args(m), nominal=nominal, points=(m.m1, m.m2))
    assert sc.dropped == ()
    bad = _with_outlier(m, 20, "m1x", 1.0)
    with pytest.raises(OutlierError, match=r"row 21 \("):
        identify_screened(*_args(bad), "ours", nominal, points=(bad.m1, bad.m2))


def test_reidentify_any_robot_recovers_a_linear_joint_error():
    """The joint re-identification of a 3RRR: a planted per-chain joint error on the Fourier basis
    (3 chains × width coefficients) is fitted with the geometry, to far below the noise."""
    from fourrrr.calibration import EPS_SCALE_RAD, reidentify

    class Basis:
        width = 4

        def __call__(self, a):
            return np.stack([np.sin(a), np.cos(a), np.sin(2 * a), np.cos(2 * a)], axis=-1)

    desc, nominal = _robot("3rrr-120")
    targets = plan("varied-phi", robot=desc)
    alpha = inverse(nominal, targets)
    g = Geometry.from_errors(_planted_of("3rrr-120", 4), desc)
    coef = np.random.default_rng(4).normal(0, 0.3, (3, 4))  # [EPS_SCALE_RAD]: ~0.3 mrad
    eps = EPS_SCALE_RAD * np.einsum("ncf,cf->nc", Basis()(alpha + g.dalpha[None, :]), coef)
    measured = forward(g, alpha + eps)
    reid = reidentify(nominal, alpha, measured, Basis(), iterations=20)
    assert reid.coef.shape == (3, 4) and reid.geometry.robot == desc
    assert reid.fit_rms < 0.05  # noise-weighted: 5 % of the tracker noise


def test_a_large_residual_fit_descends_and_converges_on_a_6rrr():
    """A 6RRR under six chains' reducer errors leaves ~71 σ to the geometry: full Gauss-Newton steps
    zig-zagged about the minimum for 50 iterations (81 -> 243 -> 81 σ ...) and the fit was refused.
    With halved steps every iterate descends and the fit converges; the paper's one-step solve gives
    a geometry that cannot be assembled, which is a CalibrationError naming the method."""
    from pathlib import Path

    from fourrrr.calibration import CalibrationError
    from fourrrr.calibration.identification import identify
    from fourrrr.measure import LaserTracker, plan, run_campaign
    from fourrrr.model.description import load_robot
    from fourrrr.model.geometry import Geometry
    from fourrrr.robots.presets import make_robot

    desc = load_robot(Path(__file__).parent / "data" / "6rrr-ring.toml")
    sim = make_robot("paper", backend="analytic", seed=0, robot=desc)
    m = run_campaign(sim, LaserTracker(seed=[0, 1]), plan("paper48", robot=desc), progress=False)
    nominal = Geometry.nominal(desc)
    fit = identify(m.targets, m.alpha_cmd, m.measured_poses, "ours", nominal=nominal)
    h = np.asarray(fit.history)
    assert np.all(np.diff(h) <= 0.0) and fit.iterations < 20
    assert h[-1] < 0.9 * h[0]
    with pytest.raises(CalibrationError, match="method 'paper': .*cannot be assembled"):
        identify(m.targets, m.alpha_cmd, m.measured_poses, "paper", nominal=nominal)
