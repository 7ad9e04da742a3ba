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
from fourrrr.compensation import load  # noqa: E402
from fourrrr.errors import ModelFileError  # noqa: E402
from fourrrr.io.shipped import shipped_model  # noqa: E402
from fourrrr.measure import TEST_POINTS, write_targets_csv  # noqa: E402

MODEL = shipped_model("residual_mlp.json")
FAR = np.array([[0.0, 101.0, 0.0], [-101.0, 0.0, 0.0]])  # 41 mm beyond the 120 mm plan: past its margin and ramp [mm]


def test_compensate_writes_sigma_per_target(tmp_path):
    """Every target gets σ_x, σ_y, σ_phi > 0 and its learned weight; at P1..P8 (inside the plan)
    weight 1 and σ_x, σ_y below the fallback's; at 41 mm beyond the plan (past its 20 mm margin and 20 mm ramp) weight 0 and
    exactly the fallback's cross-validated error."""
    comp = load(MODEL)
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
    comp = load(MODEL)
    cov = comp.covariance.copy()
    cov[0, 1] += 1.0
    comp.covariance = cov
    comp.save(tmp_path / "m.json")
    with pytest.raises(ModelFileError, match="reid_cov"):
        load(tmp_path / "m.json")


def test_repeated_targets_set_the_noise_level_the_fits_weigh_by():
    """A campaign measuring each target three times: the training's noise σ per DOF is the measured
    repeatability where it exceeds the tracker's (the servo scatter of the preset: ~4 µm against
    1.06 µm), recorded in the model's metadata, and the fit is re-weighted by it."""
    from fourrrr.compensation.registry import FitContext, fit_methods
    from fourrrr.compensation.residual_mlp import TrainConfig, noise_sigma
    from fourrrr.measure import LaserTracker, plan, run_campaign
    from fourrrr.robots.presets import make_robot

    sim = make_robot("paper", seed=0)
    m = run_campaign(sim, LaserTracker(seed=[0, 1]), np.repeat(plan("paper48"), 3, axis=0), progress=False)
    rep = m.repeatability()
    assert rep is not None and rep.n_groups_repeated == 48
    comp = fit_methods(FitContext(m, {"structured": TrainConfig(variant="structured")}))["mlp-structured"]
    noise = np.asarray(comp.meta["training"]["noise_sigma_mm_mm_rad"])
    np.testing.assert_allclose(noise, noise_sigma(rep.sigma), rtol=1e-12)
    assert noise[0] > 2.5 * 1.06e-3 and noise[1] > 2.5 * 1.06e-3
