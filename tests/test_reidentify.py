"""The joint re-identification (``calibration.reidentify``): it converges, says how, and is robust.

Planted on the analytic robot of the paper preset's robot 0 with only its reducers' transmission
error on (no noise, no quantisation, no clearance), so that a converged fit must predict the
true pose to a small fraction of the tracker's σ (1.06 µm per axis).
"""

from __future__ import annotations

import numpy as np
import pytest

from fourrrr.calibration import reidentify
from fourrrr.compensation import calibrate
from fourrrr.compensation.residual_mlp import FourierFeatures
from fourrrr.compensation.residual_mlp.selection import linear_prediction
from fourrrr.measure import LaserTracker, row_weights, run_campaign, test_points
from fourrrr.model import inverse
from fourrrr.robots.analytic import AnalyticRobot
from fourrrr.robots.presets import robot_spec
from fourrrr.studies.story import budget_plan

TRACKER_SIGMA_MM = 1.06e-3  # the tracker's σ per axis [mm]


def _robot(noise: bool = False) -> AnalyticRobot:
    spec = robot_spec("paper", 0)
    ng = spec.nongeometric.only("transmission", "noise") if noise else spec.nongeometric.only("transmission")
    return AnalyticRobot(spec.geometry, ng, seed=0, stiffness=spec.stiffness)


def _fit(robot, budget: int, tracker_sigma: float = 0.0, **kw):
    tracker = LaserTracker(seed=[0, 1], sigma_x_mm=tracker_sigma, sigma_y_mm=tracker_sigma)
    m = run_campaign(robot, tracker, budget_plan(budget, 0), progress=False)
    ident = calibrate(m.targets, m.alpha_cmd, m.measured_poses, "geometric", drop_outliers=True).identification
    feats = FourierFeatures.from_angles(m.alpha_cmd + ident.geometry.dalpha[None, :], 12)
    return m, feats, reidentify(ident.geometry, m.alpha_cmd, m.measured_poses, feats, **kw)


@pytest.mark.parametrize("budget", [100, 400, 1600])
def test_noise_free_fit_converges_at_every_budget(budget):
    """The objective never rises, the loop ends by a convergence rule (not the iteration limit),
    the fit RMS it reports is the true residual of the returned model, and that model predicts
    where P1..P8's commands land to under half the tracker's σ (the loop it replaced: 1.4 µm at 400
    poses, 69 µm at 1,600, growing with the budget; this one 0.33 µm at 100 poses, the ridge's cost)."""
    robot = _robot()
    m, feats, r = _fit(robot, budget)
    h = np.asarray(r.history)
    assert np.all(np.diff(h) <= 1e-12 * h[0])
    assert "iteration limit" not in r.stop
    pred = linear_prediction(r, feats, m.alpha_cmd, m.measured_poses)
    assert r.fit_rms == pytest.approx(
        float(np.sqrt(np.mean(((m.measured_poses - pred) * row_weights(1)) ** 2))), rel=1e-6
    )
    cmds = inverse(robot.geometry, test_points())  # commands near the plan; where the true robot goes with them
    true = np.array([robot.move(c) for c in cmds])
    model = linear_prediction(r, feats, cmds, true)
    assert np.max(np.hypot(*(model - true)[:, :2].T)) < 0.5 * TRACKER_SIGMA_MM


def test_a_slip_is_down_weighted_not_fitted():
    """A planted 30 µm slip on one pose of a noise-free campaign gets a Huber weight below 0.1, and
    moves the model's prediction at other poses by under a fifth of what it moves it by without the
    Huber loss (measured 0.43 µm against 3.0 µm)."""
    robot = _robot()
    tracker = LaserTracker(seed=[0, 1], sigma_x_mm=0.0, sigma_y_mm=0.0)
    m = run_campaign(robot, tracker, budget_plan(100, 0), progress=False)
    ident = calibrate(m.targets, m.alpha_cmd, m.measured_poses, "geometric").identification
    feats = FourierFeatures.from_angles(m.alpha_cmd + ident.geometry.dalpha[None, :], 12)
    meas = m.measured_poses.copy()
    meas[17, :2] += 30e-3 / np.sqrt(2)
    clean = reidentify(ident.geometry, m.alpha_cmd, m.measured_poses, feats)
    robust = reidentify(ident.geometry, m.alpha_cmd, meas, feats)
    plain = reidentify(ident.geometry, m.alpha_cmd, meas, feats, robust=False)
    assert robust.pose_weights[17] < 0.1 and robust.pose_weights[17] == robust.pose_weights.min()
    cmds = m.alpha_cmd[:8]
    base = linear_prediction(clean, feats, cmds, m.measured_poses[:8])
    d_robust = np.max(np.abs(linear_prediction(robust, feats, cmds, m.measured_poses[:8]) - base)[:, :2])
    d_plain = np.max(np.abs(linear_prediction(plain, feats, cmds, m.measured_poses[:8]) - base)[:, :2])
    assert d_robust < 0.2 * d_plain


def test_unconstrained_directions_stay_at_the_geometric_calibration():
    """A phi = 0 plan does not see every geometric parameter (per chain, dbeta and dL3 merge with dXO
    and dYO): along those null directions of the plan the re-identified geometry stays within 0.1 mm
    (scaled) of the geometric calibration it started from, with 100 scattered noisy poses."""
    from fourrrr.calibration import plan_identifiability
    from fourrrr.measure import parameter_scale

    robot = _robot(noise=True)
    m, feats, r = _fit(robot, 100, TRACKER_SIGMA_MM)
    ident = calibrate(m.targets, m.alpha_cmd, m.measured_poses, "geometric", drop_outliers=True).identification
    null = plan_identifiability(m.targets).null_space  # (k, 28) unit vectors in parameter units
    assert null.shape[0] == 8
    scale = parameter_scale(4)
    d = (r.geometry.errors - ident.geometry.errors) * scale
    along = (null * scale[None, :]) @ d / np.linalg.norm(null * scale[None, :], axis=1)
    assert np.max(np.abs(along)) < 0.1


def test_a_fit_stopped_at_its_iteration_limit_is_said_to_be_unconverged():
    """The training log said "40 iterations, iteration limit (40)" as if that were a stop like any other."""
    from fourrrr.calibration.reidentify import ITERATION_LIMIT
    from fourrrr.studies.story import training_line

    class Comp:
        meta = {
            "training": {
                "reidentification": {
                    "iterations": 40,
                    "stop": f"{ITERATION_LIMIT} (40)",
                    "fit_rms": 2.0,
                    "outlier_poses": 0,
                }
            }
        }

    assert "NOT CONVERGED" in training_line(Comp())  # type: ignore[arg-type]
    Comp.meta["training"]["reidentification"]["stop"] = "step below tolerance"
    assert "NOT CONVERGED" not in training_line(Comp())  # type: ignore[arg-type]
