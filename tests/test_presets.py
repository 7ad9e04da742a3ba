"""The "paper" preset looks like the paper's robot (SPEC §5): Table III repeatability, Table V
before, and after the paper's own method, each within ±30 %."""

from __future__ import annotations

import numpy as np
import pytest

from fourrrr.compensation import calibrate
from fourrrr.evaluation.metrics import PAPER_TABLE_V, error_stats
from fourrrr.evaluation.repeatability import PAPER_TABLE_III, iso9283, keyence_sensor
from fourrrr.measure import LaserTracker, dense_grid, plan, run_campaign
from fourrrr.model.description import paper_robot, shipped_robot
from fourrrr.model.geometry import Geometry
from fourrrr.robots.presets import PAPER_ANGLE_SIGMA_RAD, PAPER_LENGTH_SIGMA_MM, make_robot, preset_geometry, robot_spec

BAND = 0.30  # SPEC §5: "each within ±30%"


def within(value: float, target: float) -> bool:
    return (1 - BAND) * target <= value <= (1 + BAND) * target


def test_repeatability_like_table_iii():
    robot = make_robot("paper", backend="pymunk", seed=0)
    res = iso9283(robot, keyence_sensor(), progress=False)
    paper = np.array(list(PAPER_TABLE_III.values()))  # (6, 2): l_bar, 3S [mm]
    l_bar, three_s = float(np.mean(res.l_bar_mm)), float(np.mean(res.three_s_mm))
    assert within(l_bar, paper[:, 0].mean()), (l_bar, paper[:, 0].mean())
    assert within(three_s, paper[:, 1].mean()), (three_s, paper[:, 1].mean())
    # and every point inside Table III's span (0.002-0.004 ± 0.007-0.015 mm) widened by 30 %
    assert np.all(res.l_bar_mm <= 0.004 * (1 + BAND) + 0.0015)
    assert np.all((res.three_s_mm >= 0.007 * (1 - BAND)) & (res.three_s_mm <= 0.015 * (1 + BAND)))


def test_uncalibrated_errors_like_table_v_before(paper_campaign):
    _, _, m = paper_campaign
    s = error_stats(m.errors)
    b = PAPER_TABLE_V["before"]
    assert within(s.dx_range_mm, b["dx_mm"][1] - b["dx_mm"][0]), s.dx_range_mm
    assert within(s.dy_range_mm, b["dy_mm"][1] - b["dy_mm"][0]), s.dy_range_mm
    assert within(s.dphi_abs_max_deg, b["dphi_abs_max_deg"]), s.dphi_abs_max_deg


def test_paper_method_leaves_table_v_after(paper_campaign):
    robot, tracker, m = paper_campaign
    comp = calibrate(m.targets, m.alpha_cmd, m.measured_poses, "paper")
    dense = dense_grid(25, 60.0)
    ev = run_campaign(robot, tracker, dense, commands=comp.command(dense), progress=False)
    s = error_stats(ev.true_poses - dense)
    a = PAPER_TABLE_V["after"]
    assert within(s.dx_range_mm, a["dx_mm"][1] - a["dx_mm"][0]), s.dx_range_mm
    assert within(s.dy_range_mm, a["dy_mm"][1] - a["dy_mm"][0]), s.dy_range_mm
    assert within(s.dphi_abs_max_deg, a["dphi_abs_max_deg"]), s.dphi_abs_max_deg


def test_preset_carries_errors_geometry_cannot_represent(paper_campaign):
    """The paper's robot kept ~0.08 mm after calibration at ~0.015 mm repeatability: our
    geometric-only fit must leave residuals far above the tracker noise (SPEC §5)."""
    _, _, m = paper_campaign
    ident = calibrate(m.targets, m.alpha_cmd, m.measured_poses, "geometric").identification
    assert ident.residual_rms[0] > 20 * 1.06e-3 and ident.residual_rms[1] > 20 * 1.06e-3


def test_nominal_preset_and_random_robots():
    nominal = robot_spec("nominal")
    assert not np.any(nominal.geometry.errors)
    a, b = robot_spec("paper", robot_seed=3), robot_spec("paper", robot_seed=3)
    assert np.array_equal(a.geometry.errors, b.geometry.errors)
    assert not np.array_equal(a.geometry.errors, robot_spec("paper", robot_seed=4).geometry.errors)
    with pytest.raises(ValueError, match="unknown preset"):
        robot_spec("nope")


def test_presets_exist():
    assert preset_geometry("nominal") == Geometry.nominal()
    g = preset_geometry("paper")
    assert g.errors.shape == (28,) and np.all(np.isfinite(g.errors))
    with pytest.raises(ValueError, match="unknown preset"):
        preset_geometry("no-such-robot")


# --- presets on another robot description (SPEC §11) -----------------------------------------


def test_paper_preset_on_the_paper_description_is_the_paper_preset():
    for seed in (None, 3):
        a = robot_spec("paper", seed)
        for b in (
            robot_spec("paper", seed, robot=paper_robot()),
            robot_spec("paper", seed, robot=shipped_robot("paper-4rrr")),
        ):
            assert (b.name, b.geometry, b.stiffness) == (a.name, a.geometry, a.stiffness)
            assert b.nongeometric.to_dict() == a.nongeometric.to_dict()


@pytest.mark.parametrize("name", ["3rrr-120", "4rrr-asym"])
def test_presets_on_another_robot(name):
    robot = shipped_robot(name)
    n = robot.n_chains
    spec = robot_spec("paper", robot=robot)
    assert spec.geometry.robot == robot and spec.geometry.errors.shape == (7 * n,)
    paper_ng = robot_spec("paper").nongeometric
    assert spec.nongeometric.transmission_amp_rad.shape == (n, paper_ng.transmission_amp_rad.shape[1])
    # transmission errors of the paper's size on every chain; the paper's noise and clearance
    np.testing.assert_allclose(
        spec.nongeometric.transmission_amp_rad, paper_ng.transmission_amp_rad.mean(axis=0)[None].repeat(n, 0)
    )
    assert spec.nongeometric.clearance_mm == paper_ng.clearance_mm
    assert spec.nongeometric.servo_noise_rad == paper_ng.servo_noise_rad
    # errors drawn with the paper's tolerances (seed None -> 0), a robot seed draws another robot
    g = spec.geometry
    assert np.all(np.abs(g.errors[g.is_angle]) < 5 * PAPER_ANGLE_SIGMA_RAD)
    assert np.all(np.abs(g.errors[~g.is_angle]) < 5 * PAPER_LENGTH_SIGMA_MM)
    assert robot_spec("paper", 0, robot=robot).geometry == g
    assert robot_spec("paper", 1, robot=robot).geometry != g
    nominal = robot_spec("nominal", robot=robot)
    assert nominal.geometry == Geometry.nominal(robot)
    assert nominal.nongeometric.to_dict() == robot_spec("nominal").nongeometric.to_dict()
    assert preset_geometry("nominal", robot) == Geometry.nominal(robot)
    assert make_robot("paper", backend="analytic", robot=robot).geometry == g


def test_3rrr_robot_is_deterministic():
    """Same seeds, same commands: bit-identical campaigns of the 3RRR on both backends."""
    targets = plan("paper48", robot=shipped_robot("3rrr-120"))[::4]

    def campaign(backend, seed, robot_seed=None):
        robot = make_robot("paper", backend=backend, seed=seed, robot_seed=robot_seed, robot=shipped_robot("3rrr-120"))
        m = run_campaign(robot, LaserTracker(seed=1), targets, progress=False)
        return np.concatenate([m.true_poses, m.m1, m.m2, m.alpha_cmd], axis=1)

    for backend in ("pymunk", "analytic"):
        a = campaign(backend, 5)
        assert np.array_equal(a, campaign(backend, 5))  # exactly, not allclose
        assert not np.array_equal(a, campaign(backend, 6))  # servo noise on
        assert not np.array_equal(a, campaign(backend, 5, robot_seed=2))  # another robot of the kind
