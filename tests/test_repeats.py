"""Repeated measurements are data (issue 15.2): CSVs that measure a target several times, the
repeatability they show, the outlier test and the pose count with repeats, and the calibrate CLI."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fourrrr.calibration import check_pose_count, identify_screened, screen_outliers
from fourrrr.calibration.outliers import screen_rows
from fourrrr.calibration.pose_count import distinct_poses
from fourrrr.cli import main
from fourrrr.errors import CalibrationError, CSVFormatError, InputError, OutlierError
from fourrrr.measure import (
    LaserTracker,
    Measurements,
    plan,
    read_csv,
    read_targets_csv,
    repeat_groups,
    repeatability,
    run_campaign,
    write_csv,
)
from fourrrr.model import forward
from fourrrr.model.geometry import Geometry
from fourrrr.model.kinematics import inverse
from fourrrr.robots.analytic import AnalyticRobot
from fourrrr.robots.presets import make_robot, robot_spec

# its module fixtures are built once: the whole file runs on one pytest-xdist worker
pytestmark = pytest.mark.xdist_group("test_repeats")

K = 5  # repeats of each pose of the paper's 48-pose plan


@pytest.fixture(scope="module")
def paper_repeats():
    """The paper preset (pymunk, robot 0) measured 5 times at each paper48 pose: (robot, tracker, m)."""
    robot = make_robot("paper", backend="pymunk", seed=0, robot_seed=0)
    tracker = LaserTracker(seed=[0, 1])
    return robot, tracker, run_campaign(robot, tracker, np.repeat(plan("paper48"), K, axis=0), progress=False)


@pytest.fixture(scope="module")
def slip_free_repeats():
    """The same robot with its servo slips switched off (Gaussian settle scatter only), 48 x 5."""
    spec = robot_spec("paper", 0)
    robot = AnalyticRobot(spec.geometry, replace(spec.nongeometric, servo_slip_prob=0.0), seed=0)
    return run_campaign(robot, LaserTracker(seed=[0, 1]), np.repeat(plan("paper48"), K, axis=0), progress=False)


def _with_points(m: Measurements, m1, m2) -> Measurements:
    return Measurements(m.targets, m.alpha_cmd, m1, m2)


# --- the CSV -----------------------------------------------------------------------------------


def test_csv_round_trip_with_repeats(tmp_path, paper_repeats):
    m = paper_repeats[2]
    path = tmp_path / "rep.csv"
    write_csv(path, m)
    back = read_csv(path)
    for name in ("targets", "alpha_cmd", "m1", "m2"):
        assert np.array_equal(getattr(back, name), getattr(m, name)), name
    assert np.array_equal(back.repeat_groups(), np.repeat(np.arange(48), K))
    assert back.repeatability() == m.repeatability()


def test_copied_row_refused_naming_both_lines(tmp_path, paper_repeats):
    m = paper_repeats[2].subset(np.arange(20))
    path = tmp_path / "rep.csv"
    write_csv(path, m)
    lines = path.read_text().splitlines()
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join([*lines, lines[3]]) + "\n")  # data row 3 (file line 4) pasted again at the end
    with pytest.raises(CSVFormatError, match=r"row 21, line 22: duplicates row 3 \(line 4\) in every column") as info:
        read_csv(bad)
    assert "\n" not in str(info.value) and info.value.row == 21 and info.value.line == 22
    # A repeat with its own readings (one tracker count of O1' off) is data.
    cells = lines[3].split(",")
    cells[7] = repr(math.nextafter(float(cells[7]), math.inf))
    bad.write_text("\n".join([*lines, ",".join(cells)]) + "\n")
    assert read_csv(bad).repeatability() is not None
    # The writer refuses what the reader would: an exact copy, nothing written.
    copy = m.subset(np.r_[np.arange(20), 2])
    with pytest.raises(InputError, match=r"row 21: duplicates row 3 in every column.*nothing written"):
        write_csv(tmp_path / "never.csv", copy)
    assert not (tmp_path / "never.csv").exists()
    # A targets file, which holds no measured values, still refuses a repeated target.
    (tmp_path / "t.csv").write_text("x_mm,y_mm,phi_deg\n1,2,0\n1,2,0\n")
    with pytest.raises(CSVFormatError, match=r"row 2, line 3.*duplicates row 1 \(line 2\)"):
        read_targets_csv(tmp_path / "t.csv")


# --- the repeatability ---------------------------------------------------------------------------


def _planted(sizes, sigma, rng, slip_frac=0.0, slip=0.0) -> Measurements:
    """Targets on the paper's square, target i measured sizes[i] times: the pose scattered by
    sigma (3,) [mm, mm, rad] (a fraction slip_frac of rows by ``slip`` times more), seen by an
    ideal tracker."""
    grid = plan("paper48")
    t = np.repeat(grid[: len(sizes)], sizes, axis=0)
    scale = np.where(rng.random((t.shape[0], 1)) < slip_frac, slip, 1.0)
    poses = t + rng.standard_normal(t.shape) * sigma * scale
    m1, m2 = LaserTracker.ideal().true_points(poses)
    return Measurements(t, inverse(Geometry.nominal(), t), m1, m2)


SIGMA = np.array([4e-3, 2.5e-3, 3e-5])  # planted scatter [mm, mm, rad]


def test_repeatability_of_planted_scatter_recovered():
    rng = np.random.default_rng(7)
    sizes = np.tile([2, 3, 4, 5, 6, 8], 8)  # 48 targets, 224 rows, dof 176
    m = _planted(sizes, SIGMA, rng)
    rep = m.repeatability()
    assert rep is not None
    assert (rep.n_groups_repeated, rep.n_rows_repeated, rep.dof) == (48, 224, 176)
    assert (rep.repeats_min, rep.repeats_max) == (2, 8)
    # pooled SD: relative standard error 1/sqrt(2 dof) = 5.3 %; 4 of them
    assert np.all(np.abs(rep.sigma / SIGMA - 1) < 4 / math.sqrt(2 * rep.dof)), rep.sigma / SIGMA
    # robust (MAD) one: ~1.17 / sqrt(rows) = 7.8 % for independent rows, the leave-one-out medians
    # correlate the rows of a group: 30 % allows 3 of those
    assert np.all(np.abs(rep.robust_sigma / SIGMA - 1) < 0.30), rep.robust_sigma / SIGMA
    # slips: 8 % of the rows 20x wider. The pooled SD takes them in (expected sqrt(1 + 0.08 * 399) = 5.8x),
    # the robust one stays near the core (MAD of such a mixture: +10 %)
    m = _planted(sizes, SIGMA, np.random.default_rng(8), slip_frac=0.08, slip=20.0)
    rep = m.repeatability()
    assert rep is not None
    assert np.all(rep.sigma / SIGMA > 3.0)
    assert np.all(np.abs(rep.robust_sigma / SIGMA - 1) < 0.40), rep.robust_sigma / SIGMA
    # no target measured twice: None, and the summary line as before
    single = _planted(np.ones(20, dtype=int), SIGMA, rng)
    assert single.repeatability() is None and "repeated" not in single.summary_line()


def test_summary_line_reports_repeatability(paper_repeats):
    line = paper_repeats[2].summary_line()
    rep = paper_repeats[2].repeatability()
    assert line.startswith("240 poses: ")
    assert f"; repeated: 48 targets x 5, repeatability sx {rep.sigma_x_mm * 1e3:.2g} µm" in line


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.lists(st.integers(1, 6), min_size=3, max_size=12))
def test_permuting_rows_changes_nothing(seed, sizes):
    rng = np.random.default_rng(seed)
    m = _planted(sizes, SIGMA, rng)
    perm = rng.permutation(len(m))
    p = m.subset(perm)
    g, gp = m.repeat_groups(), p.repeat_groups()
    # the same partition of the rows (numbered by first appearance, so the labels may differ)
    assert all(np.unique(g[perm][gp == k]).size == 1 for k in np.unique(gp))
    a, b = m.repeatability(), p.repeatability()
    if max(sizes) < 2:
        assert a is None and b is None
        return
    assert a is not None and b is not None
    assert (a.n_groups_repeated, a.n_rows_repeated, a.dof) == (b.n_groups_repeated, b.n_rows_repeated, b.dof)
    np.testing.assert_allclose(a.sigma, b.sigma, rtol=1e-12, atol=0)
    np.testing.assert_allclose(a.robust_sigma, b.robust_sigma, rtol=1e-12, atol=0)


def test_repeat_groups_exact_equality():
    t = np.array([[1.0, 2.0, 0.0], [1.0, 2.0, -0.0], [1.0, 2.0 + 2e-16 * 2, 0.0], [0.0, 0.0, 0.0], [1.0, 2.0, 0.0]])
    assert repeat_groups(t).tolist() == [0, 0, 1, 2, 0]


# --- a simulated campaign with repeats -------------------------------------------------------------


def test_campaign_returns_home_before_every_repeat():
    class Recorder:
        geometry = Geometry.nominal()

        def __init__(self):
            self.moves = []

        def move(self, a):
            self.moves.append(np.array(a))
            return forward(self.geometry, a)

    r = Recorder()
    targets = np.repeat(plan("paper48")[:3], 2, axis=0)
    run_campaign(r, LaserTracker(seed=0), targets, progress=False)
    home = inverse(Geometry.nominal(), np.zeros(3))
    cmds = inverse(Geometry.nominal(), targets)
    assert len(r.moves) == 2 * len(targets)
    for j in range(len(targets)):
        assert np.array_equal(r.moves[2 * j], home) and np.array_equal(r.moves[2 * j + 1], cmds[j])


def test_paper_preset_repeatability_is_servo_scatter_plus_tracker(paper_repeats):
    """Expected: each servo's settle scatter, variance servo_noise² + slip_prob · slip², carried to
    the pose by the robot's sensitivity G = d pose / d alpha (finite differences of the compliant
    forward model at each target: ~164 mm of lever arm in x and y), plus the tracker's noise.
    Tolerance: the central 98 % of the estimator's own spread under that (linearised) model,
    sampled with the robot's noise law; the slips' heavy tail makes it wide (~±25 %)."""
    robot, tracker, m = paper_repeats
    ng, g = robot.nongeometric, robot.geometry
    targets = plan("paper48")
    cmd = inverse(g.nominal_of(), targets)
    h = 1e-6  # [rad]
    sens = np.stack(
        [(forward(g, cmd + h * e) - forward(g, cmd - h * e)) / (2 * h) for e in np.eye(4)], axis=2
    )  # (48, 3, 4) [mm/rad, mm/rad, rad/rad]
    var_servo = ng.servo_noise_rad**2 + ng.servo_slip_prob * ng.servo_slip_rad**2
    var_tracker = np.array([tracker.sigma_x_mm, tracker.sigma_y_mm, tracker.sigma_phi_rad]) ** 2
    expected = np.sqrt(np.mean(np.sum(sens**2, axis=2), axis=0) * var_servo + var_tracker)
    assert np.allclose(expected, [3.84e-3, 3.86e-3, 3.29e-5], rtol=0.01)  # ~164 mm x 22.5 µrad (+) 1 µm
    rep = m.repeatability()
    assert rep is not None and (rep.n_groups_repeated, rep.dof) == (48, 48 * (K - 1))
    rng = np.random.default_rng(2024)
    groups = np.repeat(np.arange(48), K)
    sr = np.repeat(sens, K, axis=0)
    draws = []
    for _ in range(300):
        e = np.einsum("mij,mj->mi", sr, ng.noise(rng, (48 * K, 4))) + rng.standard_normal((48 * K, 3)) * np.sqrt(
            var_tracker
        )
        r = repeatability(e, groups)
        assert r is not None
        draws.append(np.concatenate([r.sigma, r.robust_sigma]))
    lo, mid, hi = np.quantile(np.array(draws), [0.01, 0.5, 0.99], axis=0)
    assert np.allclose(mid[:3], expected, rtol=0.05)  # the pooled SD estimates the expected figure
    got = np.concatenate([rep.sigma, rep.robust_sigma])
    assert np.all((lo <= got) & (got <= hi)), (lo, got, hi)
    # the robust figure sits between the Gaussian core (servo noise alone + tracker) and the pooled SD
    core = np.sqrt(np.mean(np.sum(sens**2, axis=2), axis=0) * ng.servo_noise_rad**2 + var_tracker)
    assert np.all(core < rep.robust_sigma) and np.all(rep.robust_sigma < rep.sigma)


# --- the outlier test and the pose count ---------------------------------------------------------


def _shift_row(m: Measurements, row: int, dxy_mm) -> Measurements:
    m1, m2 = m.m1.copy(), m.m2.copy()
    m1[row] += dxy_mm
    m2[row] += dxy_mm
    return _with_points(m, m1, m2)


def test_slip_among_repeats_found(slip_free_repeats):
    m = slip_free_repeats
    clean = screen_outliers(m.targets, m.alpha_cmd, m.measured_poses, points=(m.m1, m.m2))
    assert clean.dropped == () and clean.slips == ()  # Gaussian scatter only: nothing flagged
    # a slip of 15 µm at row 77 (the size of a 7e-5 rad servo slip over a ~164 mm lever arm)
    row = 77
    s = _shift_row(m, row, [0.0, 0.015])
    scr = screen_outliers(s.targets, s.alpha_cmd, s.measured_poses, points=(s.m1, s.m2))
    assert scr.slips == (row,) and scr.dropped == ()
    assert scr.repeat_score is not None and scr.repeat_threshold is not None
    assert scr.repeat_score[row] > 1.5 * scr.repeat_threshold  # 15 µm / (1.4 µm x 1.14)
    assert not scr.kept[row] and scr.kept.sum() == len(m) - 1
    assert "from the median of its other repeats" in scr.describe_rows(s.targets, scr.slips)[0]
    # Judged row by row against the geometric fit of the others (the test without repeats), the
    # transmission error it leaves (~60 µm of scale) hides the slip.
    old, _ = screen_rows(Geometry.nominal(), s.targets, s.alpha_cmd, s.measured_poses, 30, (s.m1, s.m2))
    assert old.dropped == ()
    # identify_screened fits without the slip and does not refuse the file for it
    ident = identify_screened(s.targets, s.alpha_cmd, s.measured_poses, points=(s.m1, s.m2))
    assert ident.screen is not None and ident.screen.slips == (row,)


def test_gross_errors_among_repeats_are_refused(slip_free_repeats):
    m = slip_free_repeats
    # One row 3 mm off: further from its own repeats than any pose may be from the geometric fit
    # (bound 11.2 x its ~130 µm residual scale): an outlier, refused.
    s = _shift_row(m, 100, [3.0, 0.0])
    scr = screen_outliers(s.targets, s.alpha_cmd, s.measured_poses, points=(s.m1, s.m2))
    assert scr.dropped == (100,) and scr.slips == ()
    # 1 mm: within what the geometric test tolerates on this robot (7.6 x), so, as without repeats, not
    # refused; but 700 x its repeatability from its repeats, so left out of the fit as a slip.
    s = _shift_row(m, 100, [1.0, 0.0])
    scr = screen_outliers(s.targets, s.alpha_cmd, s.measured_poses, points=(s.m1, s.m2))
    assert scr.dropped == () and scr.slips == (100,) and not scr.kept[100]
    # Every repeat of one pose 2 mm off (a wrong target typed for all of them): the pose is judged as
    # one, its repeats do not vouch for each other.
    m1, m2 = m.m1.copy(), m.m2.copy()
    rows = np.arange(10 * K, 11 * K)
    m1[rows, 1] += 2.0
    m2[rows, 1] += 2.0
    s = _with_points(m, m1, m2)
    scr = screen_outliers(s.targets, s.alpha_cmd, s.measured_poses, points=(s.m1, s.m2))
    assert scr.dropped == tuple(rows) and scr.slips == ()
    with pytest.raises(OutlierError, match=r"5 measured poses of 240"):
        identify_screened(s.targets, s.alpha_cmd, s.measured_poses, points=(s.m1, s.m2))


def test_pose_count_counts_distinct_poses():
    ten = np.repeat(plan("paper48")[:10], 5, axis=0)
    assert distinct_poses(ten) == 10
    with pytest.raises(
        CalibrationError, match=r"10 distinct poses \(50 rows: repeats of a target count once\), fewer than the 20"
    ):
        check_pose_count(ten)
    check_pose_count(np.repeat(plan("paper48")[:20], 2, axis=0))  # 20 distinct: enough
    with pytest.raises(CalibrationError, match=r"^19 poses, fewer than the 20"):
        check_pose_count(plan("paper48")[:19])  # without repeats the message is as before


# --- the CLI end to end --------------------------------------------------------------------------


def test_calibrate_cli_on_repeats_csv(tmp_path, paper_repeats, capsys):
    m = paper_repeats[2]
    data = tmp_path / "lab.csv"
    write_csv(data, m)
    model = tmp_path / "model.json"
    assert main(["calibrate", str(data), "--method", "geometric", "-o", str(model)]) == 0
    out = capsys.readouterr().out
    assert "rank 20 of 28" in out and model.exists()
    from fourrrr.compensation import load_compensator

    ident = identify_screened(m.targets, m.alpha_cmd, m.measured_poses, points=(m.m1, m.m2))
    assert ident.screen is not None and ident.screen.dropped == () and len(ident.screen.slips) > 0
    # the saved model is the fit without the slips, bit for bit
    np.testing.assert_array_equal(
        load_compensator(model).command(m.targets[:5]), inverse(ident.geometry, m.targets[:5])
    )
    # a pasted copy of a row: refused, exit 2, nothing written
    lines = data.read_text().splitlines()
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join([*lines, lines[7]]) + "\n")
    model2 = tmp_path / "m2.json"
    assert main(["calibrate", str(bad), "-o", str(model2)]) == 2
    err = capsys.readouterr().err
    assert "row 241, line 242: duplicates row 7 (line 8)" in err and not model2.exists()
    # 10 poses measured 5 times: too few distinct poses
    few = tmp_path / "few.csv"
    write_csv(few, m.subset(np.arange(50)))
    assert main(["calibrate", str(few), "-o", str(model2)]) == 2
    assert "10 distinct poses (50 rows" in capsys.readouterr().err
