"""The headline claim over robots 0..4 of the paper preset (issue: >= 5 robot seeds, 48 poses):
the structured MLP's held-out RMS is <= 1/3 of the paper's method + IDW on every robot, and its
mean range reduction is >= 90 % in x, y and phi."""

from __future__ import annotations

import re

import numpy as np
import pytest

pytest.importorskip("torch")

from fourrrr.evaluation.metrics import error_stats, reduction_pct  # noqa: E402
from fourrrr.studies import story as pipeline  # noqa: E402
from fourrrr.studies import training_poses  # noqa: E402

ROBOTS = range(5)


@pytest.mark.slow
def test_mlp_beats_paper_method_over_five_robots():
    ratios, reds = [], []
    for k in ROBOTS:
        # the analytic backend: the same compliant equilibrium as pymunk (held-out errors agree to 0.1 µm)
        r = pipeline.run_story(robot_seed=k, seed=k, backend="analytic", out="", progress=False, quiet=True)
        before, paper, mlp = (error_stats(r.errors[m]) for m in ("before", "paper", "mlp-structured"))
        ratios.append(mlp.pos_rms_mm / paper.pos_rms_mm)
        reds.append(reduction_pct(before, mlp))
    assert max(ratios) <= 1 / 3, ratios
    for dof in ("dx", "dy", "dphi"):
        assert np.mean([d[dof] for d in reds]) >= 90.0, (dof, reds)


def test_minimum_training_poses_counts_the_reidentification_unknowns():
    """Geometry (20 identifiable at phi = 0, 28 with phi varied) plus 4 chains × 2h Fourier
    coefficients, 3 equations per pose; never below the calibration's own minimum."""
    from fourrrr.measure import plan

    flat, varied = plan("paper48"), plan("varied-phi")
    assert training_poses.minimum_training_poses(flat, 12) == 39  # ceil((20 + 96) / 3)
    assert training_poses.minimum_training_poses(varied, 12) == 42  # ceil((28 + 96) / 3)
    assert training_poses.minimum_training_poses(flat, 1) == 20  # (20 + 8) / 3 < the calibration's 20
    training_poses.check_training_poses(flat, 12)  # the paper's 48 poses: 144 equations for 116 unknowns


def test_run_story_refuses_a_lab_csv_too_small_to_train_from(tmp_path):
    from fourrrr.calibration.identification import CalibrationError
    from fourrrr.measure import CALIBRATION_PLAN, LaserTracker, run_campaign, write_csv
    from fourrrr.robots.presets import make_robot

    m = run_campaign(
        make_robot("paper", backend="analytic"), LaserTracker(seed=1), CALIBRATION_PLAN[:19], progress=False
    )
    csv = tmp_path / "lab.csv"
    write_csv(csv, m)
    out = tmp_path / "model.json"
    with pytest.raises(CalibrationError, match=rf"^{re.escape(str(csv))}: 19 poses, fewer than the 20 identifiable"):
        pipeline.run_story(measurements=str(csv), out=str(out), progress=False, quiet=True)
    assert list(tmp_path.iterdir()) == [csv]
