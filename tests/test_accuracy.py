"""The accuracy study's yardsticks (``evaluation.floor``) and the study itself (``studies.accuracy``).

Tolerances come from the simulator's physics: encoder quantisation is uniform rounding to
q = 2π / 2**20 per joint, carried to the pose by the servo-weighted transfer matrix; servo noise
is Gaussian (slips switched off) and so is the pose error it causes, to first order.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fourrrr.calibration import EPS_SCALE_RAD, workspace_grid
from fourrrr.compensation.calibrate import calibrate
from fourrrr.compensation.residual_mlp import PeriodicFeatures
from fourrrr.evaluation.floor import (
    coverage,
    dense_targets,
    fit_floor,
    oracle_compensator,
    pos_rms_um,
    score,
    transmission_basis,
    true_coefficients,
)
from fourrrr.measure import LaserTracker, row_weights, run_campaign, test_points
from fourrrr.measure import plan as named_plan
from fourrrr.model.error_model import transfer_matrix
from fourrrr.model.geometry import I_DL2, PARAMS_PER_CHAIN, Geometry
from fourrrr.robots.analytic import AnalyticRobot
from fourrrr.robots.presets import robot_spec

GAUSS_2SIGMA = math.erf(2 / math.sqrt(2))  # 0.9545: P(|z| <= 2) for a standard normal z


def _robot(*sources: str, **changes) -> AnalyticRobot:
    spec = robot_spec("paper", 0)
    return AnalyticRobot(spec.geometry, replace(spec.nongeometric.only(*sources), **changes), seed=0)


def _pos_jacobian(geometry: Geometry, poses, columns) -> np.ndarray:
    """|d(x, y) / d param| at poses (m, 3) for parameter columns: (m, len(columns)) [mm per unit]."""
    j = transfer_matrix(geometry, poses, weighted=True)[:, :2, columns]
    return np.hypot(j[:, 0], j[:, 1])


# --- PeriodicFeatures ---------------------------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(
    st.floats(0.05, 2 * np.pi),
    st.integers(0, 6),
    st.lists(st.floats(-3.0, 3.0), min_size=4, max_size=4),
    st.integers(-3, 3),
)
def test_periodic_features_identities(period, harmonics, alpha, turns):
    f = PeriodicFeatures(period, harmonics)
    a = np.array(alpha)
    phi = f(a)
    assert f.width == 2 * harmonics and phi.shape == (4, f.width)
    # sin² + cos² = 1 per harmonic; the basis repeats with the period
    np.testing.assert_allclose(phi[:, :harmonics] ** 2 + phi[:, harmonics:] ** 2, 1.0, atol=1e-12)
    np.testing.assert_allclose(f(a + turns * period), phi, atol=1e-9)
    # harmonic h at alpha is harmonic 1 at h alpha
    if harmonics >= 2:
        np.testing.assert_allclose(f(2 * a)[:, 0], phi[:, 1], atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 40), st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4))
def test_true_coefficients_reproduce_the_transmission(robot_seed, link):
    ng = robot_spec("paper", robot_seed).nongeometric
    basis = transmission_basis(ng)
    a = np.array(link)[None, :]
    model = EPS_SCALE_RAD * np.einsum("mcf,cf->mc", basis(a), true_coefficients(ng))
    np.testing.assert_allclose(model, ng.transmission(a), atol=1e-15)
    assert not np.any(true_coefficients(ng.only("encoder")))


def test_periodic_features_refuse_bad_sizes():
    from fourrrr.errors import InputError

    with pytest.raises(InputError, match="period_rad"):
        PeriodicFeatures(0.0, 2)
    with pytest.raises(InputError, match="harmonics"):
        PeriodicFeatures(1.0, -1)


# --- the oracle and the floor -------------------------------------------------------------------


def test_oracle_leaves_only_quantisation_and_clearance():
    # transmission alone: the oracle inverts it exactly (fixed point to 1e-13 rad)
    exact = _robot("transmission")
    grid = dense_targets(exact.geometry.robot)
    assert score(exact, oracle_compensator(exact), grid, 0, bias=False).rms_um() < 1e-5
    # + encoder: uniform rounding of each joint, RMS q / sqrt 12, through the transfer matrix
    quant = _robot("encoder", "transmission")
    q = quant.nongeometric.encoder_quantum_rad
    jq = _pos_jacobian(quant.geometry, grid, quant.geometry.dalpha_index)
    e = score(quant, oracle_compensator(quant), grid, 0).errors[0]
    predicted_um = q / math.sqrt(12) * math.sqrt(np.mean(np.sum(jq**2, axis=1))) * 1e3
    # 169 targets × 4 joints: the RMS of uniform rounding is known to ~2 % (1 sigma)
    assert pos_rms_um(e) == pytest.approx(predicted_um, rel=0.10)
    # + clearance: each follower ±2c; per target, first-order worst cases add up
    full = _robot("encoder", "transmission", "clearance")
    il2 = np.arange(full.geometry.n_chains) * PARAMS_PER_CHAIN + I_DL2
    bound = q / 2 * jq.sum(axis=1) + 2 * full.nongeometric.clearance_mm * _pos_jacobian(full.geometry, grid, il2).sum(
        axis=1
    )
    e = score(full, oracle_compensator(full), grid, 0).errors[0]
    assert np.all(np.hypot(e[:, 0], e[:, 1]) <= 1.05 * bound)


def test_floor_recovers_planted_transmission_without_noise():
    robot = _robot("transmission")  # no noise, no quantisation, no clearance: the data are exact
    m = run_campaign(robot, LaserTracker(seed=[0, 1]), named_plan("paper48"), progress=False)
    nominal = Geometry.nominal(robot.geometry.robot)
    ident = calibrate(m.targets, m.alpha_cmd, m.true_poses, "geometric", nominal).identification
    floor = fit_floor(ident.geometry, m.alpha_cmd, m.true_poses, robot.nongeometric)
    got, true = floor.reidentification.coef, true_coefficients(robot.nongeometric)
    h = got.shape[1] // 2
    amp_got, amp_true = np.hypot(got[:, :h], got[:, h:]), np.hypot(true[:, :h], true[:, h:])
    # every harmonic's amplitude within 1 % of the chain's first harmonic, the whole vector within 1 %
    assert np.all(np.abs(amp_got - amp_true) < 0.01 * amp_true[:, :1])
    assert np.all(np.linalg.norm(got - true, axis=1) < 0.01 * np.linalg.norm(true, axis=1))
    pts = test_points()
    held = score(robot, floor, pts, 0, bias=False).rms_um()
    oracle = score(robot, oracle_compensator(robot), pts, 0, bias=False).rms_um()
    # the fit's regularisation (what holds the directions a phi = 0 plan does not see) may bias it by
    # a small fraction of the tracker noise it is built for: 0.15 sigma_xy (0.16 µm)
    sigma_xy_um = 1e3 / row_weights(1)[0]
    assert held <= oracle + 0.15 * sigma_xy_um


# --- coverage -----------------------------------------------------------------------------------


def test_coverage_of_known_gaussian_errors():
    rng = np.random.default_rng(7)
    n = 40_000
    sigma = np.column_stack([rng.uniform(1e-3, 1e-2, n), rng.uniform(1e-3, 1e-2, n), np.full(n, 1e-5)])
    c = coverage(rng.normal(size=(n, 3)) * sigma, sigma)
    i = c["k"].index(2.0)
    tol = 4 * math.sqrt(GAUSS_2SIGMA * (1 - GAUSS_2SIGMA) / n)  # 4 binomial sigmas
    assert abs(c["x"][i] - GAUSS_2SIGMA) < tol and abs(c["y"][i] - GAUSS_2SIGMA) < tol
    assert c["gauss_axis"][i] == pytest.approx(GAUSS_2SIGMA)
    iso = rng.normal(size=(n, 3)) * 5e-3  # isotropic: radial coverage 1 - exp(-k²)
    assert abs(coverage(iso, np.full((n, 3), 5e-3))["radial"][i] - (1 - math.exp(-4))) < 0.005


class _KnownSigma:
    """Stand-in compensator: the oracle, and the first-order sigma of the pose error that Gaussian
    servo noise of sigma s per joint causes: sqrt(sum_n (J[:, n] s)²) per DOF."""

    kind = "stand-in"

    def __init__(self, robot):
        self.oracle, self.robot = oracle_compensator(robot), robot

    def command(self, targets):
        return self.oracle.command(targets)

    def predict_sigma(self, targets):
        j = transfer_matrix(self.robot.geometry, targets, weighted=True)[:, :, self.robot.geometry.dalpha_index]
        return np.sqrt(np.sum(j**2, axis=2)) * self.robot.nongeometric.servo_noise_rad


def test_study_records_coverage_of_a_predicted_sigma():
    from fourrrr.studies.accuracy import method_record

    robot = _robot("transmission", "noise", servo_slip_prob=0.0)  # Gaussian servo scatter only
    comp = _KnownSigma(robot)
    grid = workspace_grid(41, 60.0)
    s = score(robot, comp, grid, 3, bias=False)
    rec = method_record(comp, s, s)
    assert rec["sigma_source"] == "predict_sigma"
    i = rec["coverage"]["k"].index(2.0)
    tol = 4 * math.sqrt(GAUSS_2SIGMA * (1 - GAUSS_2SIGMA) / len(grid))
    assert abs(rec["coverage"]["x"][i] - GAUSS_2SIGMA) < tol
    assert abs(rec["coverage"]["y"][i] - GAUSS_2SIGMA) < tol


# --- the study ----------------------------------------------------------------------------------


def test_study_floor_beats_every_method_and_round_trips(tmp_path):
    from fourrrr.compensation.registry import BEFORE
    from fourrrr.robots.presets import make_robot
    from fourrrr.studies import story
    from fourrrr.studies.accuracy import FLOOR, ORACLE, cli, read_result
    from fourrrr.studies.accuracy_summary import format_table, summarise, summary_record

    args = ["--robots", "1", "--repeats", "3", "--backend", "analytic", "--epochs", "300", "--ensemble", "2"]
    assert cli([*args, "--out", str(tmp_path), "--no-progress"], prog="accuracy") == 0
    result = read_result(tmp_path / "accuracy.json")  # strict JSON: NaN as null
    run = result["runs"][0]
    recs = run["methods"]
    floor = recs[FLOOR]
    for k, rec in recs.items():
        if k in (FLOOR, ORACLE):
            continue
        # the true model class fitted to the same data: no method does better than 10 % below it
        assert floor["held_repeats_um"] <= 1.1 * rec["held_repeats_um"], k
        assert floor["dense_um"] <= 1.1 * rec["dense_um"], k
    # the oracle is no fit: below the floor; its bias is quantisation + clearance (~1 µm)
    assert recs[ORACLE]["held_repeats_um"] <= floor["held_repeats_um"]
    assert recs[ORACLE]["dense_bias_um"] < 2.0
    # the single pass is story.evaluate's, with its noise stream
    robot = make_robot("paper", backend="analytic", seed=0, robot_seed=0)
    before = story.evaluate(robot, None, seed=0, nominal_commands=True)["true"]
    assert recs[BEFORE]["held_single_um"] == pytest.approx(pos_rms_um(before), rel=1e-9)
    # the round trip: the table written from the study in memory is the one read back from the file
    assert (tmp_path / "accuracy.md").read_text() == format_table(result) + "\n"
    # the compact record the docs render from, written beside it: the same figures, no raw errors
    text = (tmp_path / "accuracy_summary.json").read_text()
    assert json.loads(text) == json.loads(json.dumps(summary_record(result)).replace("NaN", "null"))
    st = json.loads(text)["settings"]["paper48"]
    assert st["methods"][FLOOR]["held_repeats_um"] == list(summarise(result)["paper48"][FLOOR]["held_repeats_um"])
    assert st["coverage"]["mlp-structured"]["all"]["n"] == len(recs["mlp-structured"]["dense_errors"])
    assert len(text) < 60_000
    written = sorted(p.name for p in tmp_path.glob("accuracy_*.png"))
    assert "accuracy_methods.png" in written and (tmp_path / "accuracy_methods.json").is_file()


def test_pooled_coverage_weighs_each_run_by_its_rows():
    """Two runs of 10 and 30 rows covering 50 % and 100 % pool to 87.5 %, not their mean 75 %."""
    from fourrrr.studies.accuracy_summary import pooled_coverage

    def run(frac, n):
        cov = {"k": [2.0], "n": n, **{a: [frac] for a in ("x", "y", "both", "radial")}}
        return {"methods": {"m": {"coverage": cov}}}

    pooled = pooled_coverage([run(0.5, 10), run(1.0, 30)], "m")
    assert pooled is not None and pooled["n"] == 40
    assert pooled["y"] == pytest.approx([0.875])
    assert pooled_coverage([run(0.5, 10)], "other") is None
