"""ISO 9283 pose repeatability (SPEC §7, Eqs. 14–16, Table III)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fourrrr.cli import main
from fourrrr.evaluation.repeatability import (
    ISO_POINT_NAMES,
    ISO_POINTS,
    KEYENCE_SIGMA_MM,
    PAPER_TABLE_III,
    iso9283,
    keyence_sensor,
    rp_stats,
)
from fourrrr.measure import LaserTracker
from fourrrr.model.geometry import Geometry, random_errors
from fourrrr.model.kinematics import inverse
from fourrrr.model.nongeometric import NonGeometric
from fourrrr.robots.analytic import AnalyticRobot


class ScatterRobot:
    """A cheap stub: lands on the nominal target of each command plus Gaussian scatter.

    sigma_mm per axis in x and y, sigma_phi_rad in orientation. Records its commands.
    """

    def __init__(self, points, sigma_mm=0.0, sigma_phi_rad=0.0, seed=0):
        self.geometry = Geometry.nominal()
        cmds = inverse(self.geometry, points)
        self._targets = {c.tobytes(): p for c, p in zip(cmds, np.asarray(points, dtype=float), strict=False)}
        self.sigma = np.array([sigma_mm, sigma_mm, sigma_phi_rad])
        self.rng = np.random.default_rng(seed)
        self.log: list[bytes] = []

    def move(self, alpha_cmd):
        key = np.asarray(alpha_cmd, dtype=float).tobytes()
        self.log.append(key)
        return self._targets[key] + self.rng.standard_normal(3) * self.sigma


def test_iso_points_layout():
    assert ISO_POINT_NAMES == ("P1", "P2", "P3", "P4", "P5", "P6")
    assert ISO_POINTS.shape == (6, 3)
    assert np.array_equal(np.diff(ISO_POINTS[:, 0]), np.ones(5))  # 1 mm apart
    assert np.all(ISO_POINTS[:, 1:] == 0.0)
    assert set(PAPER_TABLE_III) == set(ISO_POINT_NAMES)
    assert PAPER_TABLE_III["P5"] == (0.0040, 0.0146)  # the paper's largest


def test_rp_stats_by_hand():
    # Four points on a unit circle around (2, 3): every l_j = 1.
    p = np.array([[3.0, 3.0], [1.0, 3.0], [2.0, 4.0], [2.0, 2.0]])
    assert rp_stats(p) == pytest.approx((1.0, 0.0), abs=1e-15)
    p = np.array([[-1.0, 0.0], [-1.0, 0.0], [2.0, 0.0]])  # barycentre 0: l = 1, 1, 2
    l_bar, s = rp_stats(p)
    assert l_bar == pytest.approx(4 / 3)
    assert s == pytest.approx(math.sqrt(((1 - 4 / 3) ** 2 * 2 + (2 - 4 / 3) ** 2) / 2))  # n - 1 = 2
    with pytest.raises(ValueError):
        rp_stats([[0.0, 0.0]])


def test_cycle_order_p6_to_p1():
    robot = ScatterRobot(ISO_POINTS)
    iso9283(robot, LaserTracker.ideal(), cycles=3, progress=False)
    cmds = inverse(Geometry.nominal(), ISO_POINTS)
    expected = [cmds[j].tobytes() for j in range(5, -1, -1)] * 3
    assert robot.log == expected


def test_zero_noise_gives_zero_rp():
    # Planted geometric errors plus the deterministic non-geometric ones (encoder,
    # transmission): no scatter at all, so every attained position repeats exactly.
    d = random_errors(np.random.default_rng(1), math.radians(0.05), 0.05, 4)
    ng = NonGeometric(transmission_amp_rad=np.full((4, 1), 1e-5), transmission_phase_rad=np.zeros((4, 1))).only(
        "encoder", "transmission"
    )
    robot = AnalyticRobot(Geometry.from_errors(d), ng, seed=0)
    res = iso9283(robot, LaserTracker.ideal(), cycles=5, progress=False)
    assert np.max(res.l_bar_mm) <= 1e-12 and np.max(res.three_s_mm) <= 1e-12
    assert np.max(res.rp_phi_deg) <= 1e-10
    # The robot is off target (geometric errors), yet perfectly repeatable.
    assert np.max(np.abs(res.mean_error_mm)) > 1e-3


def test_rayleigh_mean_distance():
    sigma = 2e-3  # mm per axis
    cycles = 2000
    res = iso9283(ScatterRobot(ISO_POINTS, sigma_mm=sigma, seed=7), LaserTracker.ideal(), cycles=cycles, progress=False)
    rayleigh_mean = sigma * math.sqrt(math.pi / 2)
    rayleigh_std = sigma * math.sqrt(2 - math.pi / 2)
    se = rayleigh_std / math.sqrt(cycles)  # ≈ 1.2 % of the mean
    assert res.attained_mm.shape == (6, cycles, 2)
    for j in range(6):
        assert abs(res.l_bar_mm[j] - rayleigh_mean) < 4 * se
        assert res.s_mm[j] == pytest.approx(rayleigh_std, rel=0.06)
    np.testing.assert_allclose(res.three_s_mm, 3 * res.s_mm)
    assert np.max(np.abs(res.mean_error_mm)) < 5 * sigma / math.sqrt(cycles)


def test_tracker_noise_adds_to_rp():
    # A perfectly repeatable robot seen through the tracker: RP is the tracker's floor;
    # through the paper's Keyence sensor it is 40x smaller.
    robot = ScatterRobot(ISO_POINTS)
    tracker = iso9283(robot, LaserTracker(seed=1), cycles=400, progress=False)
    keyence = iso9283(robot, keyence_sensor(seed=1), cycles=400, progress=False)
    sigma = math.hypot(1.048e-3, 1.071e-3) / math.sqrt(2)
    assert np.mean(tracker.l_bar_mm) == pytest.approx(sigma * math.sqrt(math.pi / 2), rel=0.05)
    assert np.mean(keyence.l_bar_mm) == pytest.approx(KEYENCE_SIGMA_MM * math.sqrt(math.pi / 2), rel=0.05)


def test_orientation_repeatability():
    sigma_phi = 1e-4
    res = iso9283(
        ScatterRobot(ISO_POINTS, sigma_phi_rad=sigma_phi, seed=3), LaserTracker.ideal(), cycles=500, progress=False
    )
    # A sample std over 500 cycles scatters by 1/sqrt(2 * 500) = 3.2 %: 15 % is > 4 SE.
    np.testing.assert_allclose(res.rp_phi_deg, math.degrees(3 * sigma_phi), rtol=0.15)
    assert np.max(res.l_bar_mm) < 1e-12  # the centre point does not move with phi


def test_format_table():
    res = iso9283(ScatterRobot(ISO_POINTS, sigma_mm=3e-3, seed=2), LaserTracker.ideal(), cycles=30, progress=False)
    text = res.format_table()
    lines = text.splitlines()
    assert "30 cycles" in lines[0]
    rows = [line for line in lines if line.startswith("P")]
    assert [r.split()[0] for r in rows] == list(ISO_POINT_NAMES)
    for j, row in enumerate(rows):
        assert f"{res.l_bar_mm[j]:.4f} ± {res.three_s_mm[j]:.4f}" in row
        ref = PAPER_TABLE_III[f"P{j + 1}"]
        assert f"{ref[0]:.4f} ± {ref[1]:.4f}" in row
    assert "paper" not in res.format_table(paper=False)


def test_bad_arguments():
    with pytest.raises(ValueError, match="cycles"):
        iso9283(ScatterRobot(ISO_POINTS), LaserTracker.ideal(), cycles=1, progress=False)
    with pytest.raises(ValueError, match="names"):
        iso9283(ScatterRobot(ISO_POINTS), LaserTracker.ideal(), cycles=2, names=("A",), progress=False)


def test_cli_repeatability(capsys):
    assert main(["repeatability", "--backend", "analytic", "--cycles", "3", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "3 cycles" in out
    for name, (l_bar, three_s) in PAPER_TABLE_III.items():
        row = next(line for line in out.splitlines() if line.startswith(name + " "))
        assert f"{l_bar:.4f} ± {three_s:.4f}" in row


# --- issue 14: any n-RRR ------------------------------------------------------------------------


def test_iso_points_scale_with_the_robots_calibration_square():
    from fourrrr.evaluation.repeatability import iso_points
    from fourrrr.model.description import RobotDescription, Workspace, shipped_robot

    assert np.array_equal(iso_points(), ISO_POINTS) and np.array_equal(
        iso_points(shipped_robot("paper-4rrr")), ISO_POINTS
    )
    assert np.array_equal(iso_points(shipped_robot("3rrr-120")), ISO_POINTS)  # the same 60 mm calibration square
    r = shipped_robot("3rrr-120")
    small = RobotDescription(r.name, r.chains, Workspace(40.0, 30.0, 5.0))
    np.testing.assert_array_equal(iso_points(small), ISO_POINTS * 0.5)  # 0.5 mm apart


def test_iso9283_on_a_3rrr():
    """The 3RRR's commands have 3 columns; a robot without scatter repeats exactly, off target by
    its geometric errors."""
    from fourrrr.model.description import shipped_robot

    desc = shipped_robot("3rrr-120")
    d = random_errors(np.random.default_rng(2), math.radians(0.05), 0.05, desc.n_chains)
    robot = AnalyticRobot(Geometry.from_errors(d, desc), NonGeometric.off(), seed=0)
    res = iso9283(robot, LaserTracker.ideal(), cycles=3, progress=False)
    assert res.attained_mm.shape == (6, 3, 2) and np.max(res.three_s_mm) <= 1e-12
    assert np.max(np.abs(res.mean_error_mm)) > 1e-3
