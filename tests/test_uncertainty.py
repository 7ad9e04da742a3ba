"""The learned model's predictive σ: its file, `fourrrr compensate --sigma`, and bad uses of it.

(Coverage of the true error is measured by the accuracy study, docs/accuracy.md; here the σ's
properties that follow from its definition: positive, the fallback's outside the domain, the same
after a save and load, refused where a model has none.)"""

from __future__ import annotations

import csv

import numpy as np
import pytest

pytest.importorskip("torch")

from fourrrr.cli import main  # noqa: E402
from fourrrr.compensation import load_compensator  # noqa: E402
from fourrrr.errors import ModelFileError  # noqa: E402
from fourrrr.io.shipped import shipped_model  # noqa: E402
from fourrrr.measure import TEST_POINTS, write_targets_csv  # noqa: E402

MODEL = shipped_model("residual_mlp.json")
FAR = np.array([[0.0, 101.0, 0.0], [-101.0, 0.0, 0.0]])  # 41 mm beyond the 120 mm plan: past its margin and ramp [mm]


def test_compensate_writes_sigma_per_target(tmp_path):
    """Every target gets σ_x, σ_y, σ_phi > 0 and its learned weight; at P1..P8 (inside the plan)
    weight 1 and σ_x, σ_y below the fallback's; at 41 mm beyond the plan (past its 20 mm margin and 20 mm ramp) weight 0 and
    exactly the fallback's cross-validated error."""
    comp = load_compensator(MODEL)
    targets = np.vstack([TEST_POINTS, FAR])
    tpath, out, spath = tmp_path / "t.csv", tmp_path / "c.csv", tmp_path / "s.csv"
    write_targets_csv(tpath, targets)
    assert (
        main(["compensate", "--model", str(MODEL), "--targets", str(tpath), "-o", str(out), "--sigma", str(spath)]) == 0
    )
    rows = list(csv.DictReader(spath.open()))
    assert list(rows[0]) == ["x_mm", "y_mm", "phi_deg", "sigma_x_mm", "sigma_y_mm", "sigma_phi_deg", "learned_weight"]
    sig = np.array([[float(r["sigma_x_mm"]), float(r["sigma_y_mm"]), float(r["sigma_phi_deg"])] for r in rows])
    w = np.array([float(r["learned_weight"]) for r in rows])
    # the targets come back as the numbers they were (the file is read by other tools, not by numpy)
    back = np.array([[float(r["x_mm"]), float(r["y_mm"]), float(r["phi_deg"])] for r in rows])
    np.testing.assert_array_equal(back[:, :2], targets[:, :2])
    np.testing.assert_allclose(np.radians(back[:, 2]), targets[:, 2], atol=1e-15)
    assert np.all(sig > 0) and np.all(np.isfinite(sig))
    np.testing.assert_array_equal(w[:8], 1.0)
    np.testing.assert_array_equal(w[8:], 0.0)
    fallback = np.asarray(comp.domain.fallback_sigma)
    np.testing.assert_allclose(sig[8:, :2], np.tile(fallback[:2], (2, 1)), rtol=1e-6)
    assert np.all(sig[:8, :2] < fallback[None, :2])
    np.testing.assert_allclose(sig[:, :2], comp.predict_sigma(targets)[:, :2], rtol=1e-6)


def test_sigma_is_refused_for_a_model_without_one(tmp_path, paper_campaign):
    from fourrrr.measure import write_csv

    data, model = tmp_path / "d.csv", tmp_path / "g.json"
    write_csv(data, paper_campaign[2])
    assert main(["calibrate", str(data), "--method", "geometric", "-o", str(model)]) == 0
    tpath, out, spath = tmp_path / "t.csv", tmp_path / "c.csv", tmp_path / "s.csv"
    write_targets_csv(tpath, TEST_POINTS)
    assert (
        main(["compensate", "--model", str(model), "--targets", str(tpath), "-o", str(out), "--sigma", str(spath)]) == 2
    )
    assert not out.exists() and not spath.exists()
    assert (
        main(["compensate", "--model", str(MODEL), "--targets", str(tpath), "-o", str(out), "--sigma", str(out)]) == 2
    )
    assert not out.exists()


def test_a_covariance_that_is_not_one_is_refused(tmp_path):
    """A model file whose re-identification covariance is not symmetric is refused at load."""
    comp = load_compensator(MODEL)
    cov = comp.covariance.copy()
    cov[0, 1] += 1.0
    comp.covariance = cov
    comp.save(tmp_path / "m.json")
    with pytest.raises(ModelFileError, match="reid_cov"):
        load_compensator(tmp_path / "m.json")


def test_repeated_targets_set_the_noise_level_the_fits_weigh_by():
    """A campaign measuring each target three times: the training's noise σ per DOF is the measured
    repeatability where it exceeds the tracker's (the servo scatter of the preset: ~4 µm against
    1.06 µm), recorded in the model's metadata, and the fit is re-weighted by it."""
    from fourrrr.compensation.registry import FitContext, fit_methods
    from fourrrr.compensation.residual_mlp import MLPTrainConfig, noise_sigma
    from fourrrr.measure import LaserTracker, plan, run_campaign
    from fourrrr.robots.presets import make_robot

    sim = make_robot("paper", seed=0)
    m = run_campaign(sim, LaserTracker(seed=[0, 1]), np.repeat(plan("paper48"), 3, axis=0), progress=False)
    rep = m.repeatability()
    assert rep is not None and rep.n_groups_repeated == 48
    comp = fit_methods(FitContext(m, {"structured": MLPTrainConfig(variant="structured")}))["mlp-structured"]
    noise = np.asarray(comp.meta["training"]["noise_sigma_mm_mm_rad"])
    np.testing.assert_allclose(noise, noise_sigma(rep.sigma), rtol=1e-12)
    assert noise[0] > 2.5 * 1.06e-3 and noise[1] > 2.5 * 1.06e-3


def test_a_joint_sigma_that_is_not_one_is_refused(tmp_path):
    """The servos' scatter in a model file must be a number >= 0: refused at save and, in a file
    written otherwise (checksum intact), at load; the error names the field."""
    import json

    from fourrrr.io import model_file

    comp = load_compensator(MODEL)
    assert comp.joint_sigma is not None and comp.joint_sigma > 0
    comp.save(tmp_path / "m.json")
    comp.joint_sigma = -comp.joint_sigma
    with pytest.raises(ModelFileError, match="joint_sigma_rad"):
        comp.save(tmp_path / "neg.json")
    doc = json.loads((tmp_path / "m.json").read_text())
    doc["payload"]["uncertainty_model"]["joint_sigma_rad"] = -1e-5
    doc["sha256"] = model_file._digest(doc)
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    with pytest.raises(ModelFileError, match="joint_sigma_rad"):
        load_compensator(tmp_path / "bad.json")


def test_sigma_in_the_plane_is_the_servo_scatter_through_the_kinematics():
    """Where the model commands, σ_x² and σ_y² are the ensemble's, the covariance's and the joint
    scatter's through the joint-to-pose transfer at the commanded pose; with the covariance and the
    joint scatter removed, the constant per-DOF scatter alone."""
    from fourrrr.compensation.residual_mlp.features import joint_scatter_gain

    comp = load_compensator(MODEL)
    x = comp.predistort(TEST_POINTS)
    full = comp.predict_sigma(TEST_POINTS)
    comp.covariance = None
    servo = comp.predict_sigma(TEST_POINTS)
    np.testing.assert_allclose(servo[:, :2], comp.joint_sigma * joint_scatter_gain(comp.geometry, x)[:, :2], rtol=1e-9)
    np.testing.assert_allclose(servo[:, 2], comp.residual_sigma[2], rtol=1e-9)
    assert np.all(full[:, :2] > servo[:, :2])
    comp.joint_sigma = None
    np.testing.assert_allclose(comp.predict_sigma(TEST_POINTS), np.tile(comp.residual_sigma, (8, 1)), rtol=1e-9)


def test_interval_sigma_reads_the_tail_of_slipping_servos():
    """For Gaussian residuals the interval σ is their σ (to the quantile's sampling error). The
    paper preset's moves are a mixture: about a third has a servo slip (4 servos at 10 % each),
    some 15× the settle scatter. ±2 RMS holds fewer than a Gaussian's 95.4 % of such a mixture
    (92 %), and ±2 interval σ holds that share."""
    from fourrrr.compensation.residual_mlp.selection import INTERVAL_K, interval_sigma

    rng = np.random.default_rng(0)
    n = 20_000
    g = rng.normal(size=(n, 1))
    assert abs(interval_sigma(g)[0] - 1.0) < 0.03
    slips = np.where(rng.random((n, 1)) < 1 - 0.9**4, 15.0, 1.0) * rng.normal(size=(n, 1))
    rms = float(np.sqrt(np.mean(slips**2)))
    assert np.mean(np.abs(slips) <= INTERVAL_K * rms) < 0.93
    s = interval_sigma(slips)[0]
    assert s > rms
    assert abs(np.mean(np.abs(slips) <= INTERVAL_K * s) - 0.9545) < 0.005


def test_sigma_covers_fresh_moves_on_a_robot_whose_campaign_read_little_y_scatter():
    """Paper preset robot 1, noise seed 0, the paper's 48 poses: the campaign's y residuals read
    2.6 µm of scatter where the robot's moves scatter 3.4 µm. σ pools x and y through the
    kinematics and takes the cross-validated error, and |error| <= 2 σ holds on >= 90 % of the
    dense grid's moves per axis (169 targets: 90 % is 3.7 binomial σ below the 95.4 % aimed at;
    a σ from the y residuals alone covered 87 %)."""
    from fourrrr.compensation.registry import FitContext, fit_methods
    from fourrrr.compensation.residual_mlp import MLPTrainConfig
    from fourrrr.evaluation.floor import coverage, dense_targets, noise_free_copy, score
    from fourrrr.measure import LaserTracker, plan, run_campaign
    from fourrrr.model.description import load_robot
    from fourrrr.robots.presets import make_robot

    sim = make_robot("paper", seed=0, robot_seed=1)
    m = run_campaign(sim, LaserTracker(seed=[0, 1]), plan("paper48"), progress=False)
    comp = fit_methods(FitContext(m, {"structured": MLPTrainConfig(variant="structured", seed=0)}))["mlp-structured"]
    grid = dense_targets(load_robot(None))
    e = score(sim, comp, grid, 0, 1, noise_free=noise_free_copy(sim)).errors[0]
    c = coverage(e, comp.predict_sigma(grid))
    i = c["k"].index(2.0)
    assert c["x"][i] >= 0.90 and c["y"][i] >= 0.90
