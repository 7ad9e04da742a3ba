"""Planted cases of the learned model's silent failures (issue 15), each of which the structured
MLP of before the cross-validated model failed: a scattered plan's corners, a constant
orientation offset, a phi-varied plan, servo scatter on a robot of mild transmission error.

Scored with the simulator's true pose on the pymunk "paper" preset; tolerances are stated beside
each assertion."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("torch")

from fourrrr.calibration.sensitivity import workspace_grid  # noqa: E402
from fourrrr.compensation.registry import FitContext, fit_methods  # noqa: E402
from fourrrr.compensation.residual_mlp import MLPTrainConfig  # noqa: E402
from fourrrr.measure import LaserTracker, Measurements, plan, run_campaign, test_points  # noqa: E402
from fourrrr.robots.presets import BACKENDS, make_robot, robot_spec  # noqa: E402
from fourrrr.studies.story import budget_plan, evaluate  # noqa: E402

STRUCT, IDW = "mlp-structured", "geometric+idw"
GRID = workspace_grid(13, 60.0)  # the 120 mm calibration square at 10 mm [mm]
REPEATS = 10  # repeated moves per held-out point when servo scatter is scored [-]
MILD = 0.03  # the mild robot's reducer errors, as a fraction of the preset's (~0.3 µm at the pose) [-]


def _fit(m: Measurements, seed: int = 0) -> dict:
    return fit_methods(
        FitContext(m, {"structured": MLPTrainConfig(variant="structured", seed=seed)}), model_based_only=False
    )


def _rms_xy_um(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(e[..., 0] ** 2 + e[..., 1] ** 2)) * 1e3)


def test_scattered_plan_corners_are_not_wild_and_sigma_flags_them():
    """100 Halton poses over the square: targets near its corners are away from the data. The
    learned model must not be worse there than the geometric + IDW fallback (whose error at the
    corners is the uncalibrated robot's scale, ~0.1 mm), and its stated σ must cover the true error
    at >= 90 % of the dense grid per axis (2 σ; a Gaussian gives 95 %)."""
    sim = make_robot("paper", seed=0, robot_seed=0)
    m = run_campaign(sim, LaserTracker(seed=[0, 1]), budget_plan(100, 0), progress=False)
    comps = _fit(m)
    e = evaluate(sim, comps[STRUCT], GRID, seed=0)["true"]
    base = evaluate(sim, comps[IDW], GRID, seed=0)["true"]
    corners = np.max(np.abs(GRID[:, :2]), axis=1) >= 50.0
    assert np.max(np.hypot(e[corners, 0], e[corners, 1])) <= np.max(np.hypot(base[corners, 0], base[corners, 1]))
    assert _rms_xy_um(e) <= 0.25 * _rms_xy_um(base)  # inside the plan the learned model is what it is for
    sigma = comps[STRUCT].predict_sigma(GRID)
    covered = np.abs(e[:, :2]) <= 2.0 * sigma[:, :2]
    assert covered.mean() >= 0.90


def test_constant_orientation_offset_keeps_the_learned_model():
    """The tracker's targets mounted 0.85° off the platform: every measured phi is offset. The
    learned model's domain is in the commanded frame, so at the plan's own targets and at P1..P8
    it commands with full weight (before: 0.76, from a box of the *measured* orientations)."""
    sim = make_robot("paper", seed=0)
    m = run_campaign(sim, LaserTracker(seed=[0, 1]), plan("paper48"), progress=False)
    off = np.radians(-0.85)
    rot = np.array([[np.cos(off), -np.sin(off)], [np.sin(off), np.cos(off)]])
    centre = 0.5 * (m.m1 + m.m2)
    shifted = Measurements(m.targets, m.alpha_cmd, centre + (m.m1 - centre) @ rot.T, centre + (m.m2 - centre) @ rot.T)
    assert np.allclose(shifted.measured_poses[:, 2] - m.measured_poses[:, 2], off, atol=1e-9)
    comp = _fit(shifted)[STRUCT]
    assert np.all(comp.domain.weight(test_points()) == 1.0)
    assert np.all(comp.domain.weight(m.targets) == 1.0)


def test_phi_varied_plan_is_at_least_as_good_as_the_grid():
    """The varied-phi plan (48 poses, ±2°) makes more of the geometry identifiable; the learned
    model on it must be at least as good on P1..P8 as on the phi = 0 grid (10 % slack for the
    different noise draws of two campaigns; before: twice as bad)."""
    out = {}
    for name in ("paper48", "varied-phi"):
        errs = []
        for rs in (0, 1):
            sim = make_robot("paper", seed=rs, robot_seed=rs)
            m = run_campaign(sim, LaserTracker(seed=[rs, 1]), plan(name), progress=False)
            comp = _fit(m, rs)[STRUCT]
            errs.append(np.stack([evaluate(sim, comp, seed=100 + k)["true"] for k in range(3)]))
        out[name] = _rms_xy_um(np.stack(errs))
    assert out["varied-phi"] <= 1.1 * out["paper48"]


def test_servo_scatter_on_mild_transmission_does_not_lose_to_the_baseline():
    """Servo scatter like the paper's Table III on a robot whose reducers are thirty times milder
    than the preset's: there is little for the learned model to learn. Over 10 repeated moves at
    P1..P8 it must not be worse than the geometric + IDW baseline it falls back to (5 % slack: one
    campaign's noise; before: 7.5 µm against 5.9)."""
    spec = robot_spec("paper", 3)
    ng = replace(spec.nongeometric, transmission_amp_rad=MILD * spec.nongeometric.transmission_amp_rad)
    sim = BACKENDS["pymunk"](spec, ng, 0)
    m = run_campaign(sim, LaserTracker(seed=[0, 1]), plan("paper48"), progress=False)
    comps = _fit(m)
    rms = {
        k: _rms_xy_um(np.stack([evaluate(sim, comps[k], seed=100 + j)["true"] for j in range(REPEATS)]))
        for k in (STRUCT, IDW)
    }
    assert rms[STRUCT] <= 1.05 * rms[IDW]
