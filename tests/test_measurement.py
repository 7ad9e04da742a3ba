"""Laser tracker (Eq. 12), plans, campaigns and the CSV files (SPEC §6, §10)."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fourrrr.cli import main
from fourrrr.io.files import PathError
from fourrrr.measure import (
    CALIBRATION_PLAN,
    PLANS,
    TEST_POINT_NAMES,
    TEST_POINTS,
    CSVFormatError,
    LaserTracker,
    Measurements,
    dense_grid,
    grid_plan,
    measurement_columns,
    plan,
    pose_from_points,
    read_commands_csv,
    read_csv,
    read_targets_csv,
    run_campaign,
    test_points,
    varied_phi_plan,
    write_commands_csv,
    write_csv,
    write_targets_csv,
)
from fourrrr.model import forward, inverse
from fourrrr.model.description import paper_robot, parse_robot_toml, robot_text, shipped_robot
from fourrrr.model.geometry import Geometry, random_errors
from fourrrr.model.nongeometric import NonGeometric
from fourrrr.robots.analytic import AnalyticRobot

HEADER = "x_mm,y_mm,phi_deg,alpha1_deg,alpha2_deg,alpha3_deg,alpha4_deg,m1x_mm,m1y_mm,m2x_mm,m2y_mm"


# --- tracker ---------------------------------------------------------------------------------


@settings(max_examples=100, deadline=None)
@given(x=st.floats(-150, 150), y=st.floats(-150, 150), phi=st.floats(-3.14159, 3.14159), offset=st.floats(1.0, 500.0))
def test_eq12_inverts_noise_free_points(x, y, phi, offset):
    tracker = LaserTracker(0.0, 0.0, offset_mm=offset)
    pose = np.array([x, y, phi])
    m1, m2 = tracker.measure(pose)
    assert np.linalg.norm(m2 - m1) == pytest.approx(offset, rel=1e-12)
    back = pose_from_points(m1, m2)
    assert back.shape == (3,)
    assert np.max(np.abs(back - pose)) <= 1e-12


def test_eq12_vectorised_and_matches_paper_form():
    rng = np.random.default_rng(3)
    poses = np.column_stack([rng.uniform(-80, 80, (50, 2)), rng.uniform(-1.5, 1.5, 50)])
    m1, m2 = LaserTracker.ideal().measure(poses)
    assert m1.shape == m2.shape == (50, 2)
    back = pose_from_points(m1, m2)
    np.testing.assert_allclose(back, poses, atol=1e-12, rtol=0)
    # The paper's printed form sgn(dy) acos|dx / r| agrees for |phi| < 90°.
    d = m2 - m1
    paper = np.sign(d[:, 1]) * np.arccos(np.abs(d[:, 0] / np.hypot(d[:, 0], d[:, 1])))
    np.testing.assert_allclose(paper, poses[:, 2], atol=1e-9)


def test_coincident_points_rejected():
    with pytest.raises(ValueError, match="coincide"):
        pose_from_points([1.0, 2.0], [1.0, 2.0])


def test_tracker_noise_statistics():
    tracker = LaserTracker(seed=11)
    n = 20000
    m1, m2 = tracker.measure(np.zeros((n, 3)))
    ideal1, ideal2 = LaserTracker.ideal().measure(np.zeros((n, 3)))
    for m, ideal in ((m1, ideal1), (m2, ideal2)):
        e = m - ideal
        # std of a sample std ~ sigma / sqrt(2n) = 0.5 %: 3 % is > 5 sigma.
        assert np.std(e[:, 0], ddof=1) == pytest.approx(1.048e-3, rel=0.03)
        assert np.std(e[:, 1], ddof=1) == pytest.approx(1.071e-3, rel=0.03)
        assert abs(e.mean(axis=0)).max() < 5 * 1.071e-3 / math.sqrt(n)
    # The four noise components are independent.
    e = np.column_stack([m1 - ideal1, m2 - ideal2])
    corr = np.corrcoef(e.T)
    assert np.max(np.abs(corr - np.eye(4))) < 0.04
    # Orientation noise as predicted: sqrt(2) sigma_y / offset.
    phi = pose_from_points(m1, m2)[:, 2]
    assert np.std(phi, ddof=1) == pytest.approx(tracker.sigma_phi_rad, rel=0.03)


def test_tracker_seeded():
    poses = np.tile(CALIBRATION_PLAN[:5], (3, 1))
    a = LaserTracker(seed=5).measure(poses)
    b = LaserTracker(seed=5).measure(poses)
    c = LaserTracker(seed=6).measure(poses)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])
    t = LaserTracker(seed=5)
    first = t.measure(poses)[0]
    t.reseed(5)
    assert np.array_equal(t.measure(poses)[0], first)


@pytest.mark.parametrize("kw", [{"sigma_x_mm": -1.0}, {"sigma_y_mm": float("nan")}, {"offset_mm": 0.0}])
def test_tracker_rejects_bad_parameters(kw):
    with pytest.raises(ValueError):
        LaserTracker(**kw)


# --- plans ---------------------------------------------------------------------------------


def test_calibration_plan():
    p = CALIBRATION_PLAN
    assert p.shape == (48, 3)
    assert len({tuple(r) for r in p}) == 48
    assert not any((r[0] == 0 and r[1] == 0) for r in p)
    assert np.all(np.abs(p[:, :2]) <= 60.0) and np.all(p[:, 2] == 0.0)
    assert set(np.unique(p[:, 0])) == set(np.unique(p[:, 1])) == {-60.0, -40.0, -20.0, 0.0, 20.0, 40.0, 60.0}
    # Documented order: row-major, y in the outer loop.
    assert np.array_equal(p[:7, 0], [-60, -40, -20, 0, 20, 40, 60]) and np.all(p[:7, 1] == -60)
    order = np.lexsort((p[:, 0], p[:, 1]))
    assert np.array_equal(order, np.arange(48))
    # Nearest neighbour of every pose is 20 mm away.
    d = np.hypot(p[:, None, 0] - p[None, :, 0], p[:, None, 1] - p[None, :, 1]) + np.eye(48) * 1e9
    assert np.allclose(d.min(axis=1), 20.0)
    assert not p.flags.writeable


def test_test_points_exactly_as_spec():
    expected = {
        "P1": (30, 0),
        "P2": (0, 30),
        "P3": (30, 30),
        "P4": (-30, 0),
        "P5": (-30, 30),
        "P6": (0, -30),
        "P7": (-30, -30),
        "P8": (30, -30),
    }
    assert TEST_POINT_NAMES == tuple(expected)
    assert TEST_POINTS.shape == (8, 3)
    for name, row in zip(TEST_POINT_NAMES, TEST_POINTS, strict=False):
        assert tuple(row) == (*expected[name], 0.0)
    # Held out: none is a calibration pose; each lies midway between grid lines.
    assert not {tuple(r) for r in TEST_POINTS} & {tuple(r) for r in CALIBRATION_PLAN}


def test_other_plans():
    g = dense_grid()
    assert g.shape == (625, 3) and np.any((g[:, 0] == 0) & (g[:, 1] == 0))
    assert g[:, :2].min() == -60 and g[:, :2].max() == 60
    assert grid_plan(7, 60.0, include_origin=True).shape == (49, 3)
    assert grid_plan(4, 60.0).shape == (16, 3)  # even n: no origin to drop
    v = varied_phi_plan()
    assert v.shape == (48, 3)
    assert np.array_equal(v[:, :2], CALIBRATION_PLAN[:, :2])
    assert set(np.round(np.degrees(v[:, 2]), 12)) == {-2.0, 2.0}
    assert abs(np.sum(np.sign(v[:, 2]))) <= 2  # balanced
    assert np.array_equal(PLANS["varied-phi"](), v)
    inverse(Geometry.nominal(), v)  # every pose reachable (raises otherwise)
    with pytest.raises(ValueError):
        grid_plan(1, 60.0)


# --- CSV ---------------------------------------------------------------------------------


def _measurements(n=48, seed=0, phi_deg=0.0) -> Measurements:
    rng = np.random.default_rng(seed)
    targets = grid_plan(7, 60.0)[:n].copy()
    targets[:, 2] = np.radians(phi_deg) + rng.normal(0, 0.01, n)  # arbitrary radian floats
    alpha = inverse(Geometry.nominal(), targets)
    # errors of a real robot's size: 0.05 mm and 1 mrad (read_csv refuses implausible rows)
    m1, m2 = LaserTracker(seed=seed).measure(targets + rng.normal(0, 1.0, targets.shape) * [0.05, 0.05, 1e-3])
    return Measurements(targets, alpha, m1, m2)


def test_csv_round_trip_bit_exact(tmp_path):
    m = _measurements()
    path = tmp_path / "data.csv"
    write_csv(path, m)
    text = path.read_text()
    assert text.splitlines()[0] == HEADER
    assert ",".join(measurement_columns(4)) == HEADER
    back = read_csv(path, min_rows=48)
    assert len(back) == 48 and back.true_poses is None
    for name in ("targets", "alpha_cmd", "m1", "m2"):
        assert getattr(back, name).tobytes() == getattr(m, name).tobytes(), name
    # And the file is stable: rewriting what was read gives the same bytes.
    write_csv(tmp_path / "again.csv", back)
    assert (tmp_path / "again.csv").read_text() == text
    # No temp files left behind.
    assert sorted(os.listdir(tmp_path)) == ["again.csv", "data.csv"]


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0, allow_nan=False), min_size=1, max_size=20, unique=True))  # reachable: |phi| < 57°
def test_angle_text_round_trip_any_float(tmp_path_factory, phis):
    path = tmp_path_factory.mktemp("t") / "targets.csv"
    t = np.column_stack([np.arange(len(phis), dtype=float), np.zeros(len(phis)), phis])
    write_targets_csv(path, t)
    assert read_targets_csv(path).tobytes() == t.tobytes()


def test_lab_degrees_read_correctly(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text("x_mm,y_mm,phi_deg\n1,2,30\n3,4,-2.5\n")
    t = read_targets_csv(path)
    np.testing.assert_array_max_ulp(t, np.array([[1, 2, math.radians(30)], [3, 4, math.radians(-2.5)]]), maxulp=1)
    # Degrees convert with correct rounding: 30° is the double nearest to pi/6
    # (0.52359877559829887307...), one ulp above math.pi / 6.
    assert t[0, 2] == 0.5235987755982989


def test_targets_and_commands_round_trip(tmp_path):
    m = _measurements(10)
    write_targets_csv(tmp_path / "t.csv", m.targets)
    assert (tmp_path / "t.csv").read_text().splitlines()[0] == "x_mm,y_mm,phi_deg"
    assert read_targets_csv(tmp_path / "t.csv").tobytes() == m.targets.tobytes()
    write_commands_csv(tmp_path / "c.csv", m.targets, m.alpha_cmd)
    assert (tmp_path / "c.csv").read_text().splitlines()[
        0
    ] == "x_mm,y_mm,phi_deg,alpha1_deg,alpha2_deg,alpha3_deg,alpha4_deg"
    t, a = read_commands_csv(tmp_path / "c.csv")
    assert t.tobytes() == m.targets.tobytes() and a.tobytes() == m.alpha_cmd.tobytes()


def _good_lines(tmp_path) -> list[str]:
    write_csv(tmp_path / "good.csv", _measurements(5))
    return (tmp_path / "good.csv").read_text().splitlines()


def _set_cell(line: str, col: int, value: str) -> str:
    cells = line.split(",")
    cells[col] = value
    return ",".join(cells)


@pytest.mark.parametrize(
    "mutate, pattern",
    [
        # header faults (line 1)
        (lambda L: [L[0].replace("phi_deg", "phi_rad")] + L[1:], r"line 1, column 'phi_deg'.*'phi_rad'"),
        (
            lambda L: [L[0].rsplit(",", 1)[0]] + [row.rsplit(",", 1)[0] for row in L[1:]],
            r"line 1, column 'm2y_mm'.*lacks",
        ),
        (lambda L: [L[0] + ",extra"] + [row + ",1.0" for row in L[1:]], r"line 1, column 'extra'.*unexpected"),
        (lambda L: [",".join(L[0].split(",")[1:] + ["x_mm"])] + L[1:], r"line 1, column 'x_mm'.*out of order"),
        (lambda L: [], r"empty file"),
        # data faults: row 3 is file line 4
        (lambda L: L[:3] + [L[3].rsplit(",", 1)[0]] + L[4:], r"row 3, line 4: 10 fields, expected 11"),
        (lambda L: L[:3] + [L[3] + ",7"] + L[4:], r"row 3, line 4: 12 fields, expected 11"),
        (lambda L: L[:3] + [_set_cell(L[3], 1, "")] + L[4:], r"row 3, line 4, column 'y_mm': empty cell"),
        (lambda L: L[:3] + [_set_cell(L[3], 8, "  ")] + L[4:], r"row 3, line 4, column 'm1y_mm': empty cell"),
        (
            lambda L: L[:3] + [_set_cell(L[3], 4, "12.3abc")] + L[4:],
            r"row 3, line 4, column 'alpha2_deg': '12.3abc' is not a number",
        ),
        (
            lambda L: L[:3] + [_set_cell(L[3], 7, "nan")] + L[4:],
            r"row 3, line 4, column 'm1x_mm': 'nan' is not a finite",
        ),
        (
            lambda L: L[:3] + [_set_cell(L[3], 10, "-inf")] + L[4:],
            r"row 3, line 4, column 'm2y_mm': '-inf' is not a finite",
        ),
        # a repeated target is a repeat measurement; a row equal to another in every column is a copy
        (lambda L: L[:5] + [L[2]], r"row 5, line 6: duplicates row 2 \(line 3\) in every column"),
        # issue 28, class 3: what Python's float() reads but the format's numbers are not
        (lambda L: [L[0].replace("x_mm", "x_mm ", 1)] + L[1:], r"line 1, column 'x_mm'.*'x_mm ' \(spaces"),
        *[
            (
                lambda L, v=v: L[:3] + [_set_cell(L[3], 4, v)] + L[4:],
                rf"row 3, line 4, column 'alpha2_deg': '{v}' is not a number \(ASCII decimal",
            )
            for v in ("1_0", "-60.03_9", "\uff11\uff10", "\u0661\u0660", "0x10", "1e")
        ],
        (
            lambda L: L[:3] + [_set_cell(L[3], 4, "infinity")] + L[4:],
            r"row 3, line 4, column 'alpha2_deg': 'infinity' is not a finite",
        ),
        (
            lambda L: L[:3] + [_set_cell(L[3], 5, "1e300")] + L[4:],
            r"row 3, line 4, column 'alpha3_deg': alpha3_deg = 1e\+300 is no joint angle",
        ),
    ],
)
def test_malformed_csv_named(tmp_path, mutate, pattern):
    lines = mutate(_good_lines(tmp_path))
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines) + ("\n" if lines else ""))
    with pytest.raises(CSVFormatError, match=pattern) as info:
        read_csv(bad)
    assert isinstance(info.value, ValueError)
    assert str(bad) in str(info.value)


def test_min_rows_and_blank_lines(tmp_path):
    lines = _good_lines(tmp_path)
    path = tmp_path / "few.csv"
    path.write_text("\n".join(lines[:1] + [lines[1], "", lines[2]]) + "\n\n")
    assert len(read_csv(path)) == 2
    with pytest.raises(CSVFormatError, match="2 data rows, need at least 48"):
        read_csv(path, min_rows=48)
    # A blank line does not count as a data row, but line numbers stay true to the file.
    path.write_text("\n".join(lines[:1] + [lines[1], "", _set_cell(lines[2], 0, "x")]) + "\n")
    with pytest.raises(CSVFormatError, match=r"row 2, line 4, column 'x_mm'"):
        read_csv(path)


def test_other_csv_kinds_validated(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text("x_mm,y_mm,phi_deg\n1,2,0\n1,2,0\n")
    with pytest.raises(CSVFormatError, match="row 2, line 3.*duplicates row 1"):
        read_targets_csv(path)
    path.write_text("x_mm,y_mm,phi_deg,alpha1_deg,alpha2_deg,alpha3_deg\n")
    with pytest.raises(CSVFormatError, match="column 'alpha4_deg'"):
        read_commands_csv(path)


def test_failed_write_never_clobbers(tmp_path, monkeypatch):
    path = tmp_path / "data.csv"
    good = _measurements(6)
    write_csv(path, good)
    before = path.read_bytes()
    # Invalid data: refused before anything is written.
    t = good.targets.copy()
    t[3, 1] = np.nan
    with pytest.raises(ValueError, match=r"row 4, column 'y_mm' is nan"):
        write_targets_csv(path, t)
    dup = good.targets.copy()
    dup[4] = dup[1]
    with pytest.raises(ValueError, match="row 5.*duplicates row 2"):
        write_commands_csv(path, dup, good.alpha_cmd)
    # A failure at the last step (the rename) leaves the old file and no temp file.
    import fourrrr.measure.files as mm

    def boom(src, dst):
        raise OSError("disk gone")

    monkeypatch.setattr(mm.os, "replace", boom)
    with pytest.raises(PathError, match="disk gone; nothing written"):
        write_csv(path, _measurements(6, seed=1))
    assert path.read_bytes() == before
    assert os.listdir(tmp_path) == ["data.csv"]
    # A failure while formatting (mid-file) too.
    monkeypatch.undo()
    import fourrrr.measure.csv_table as table

    monkeypatch.setattr(table, "_deg_text", lambda x: (_ for _ in ()).throw(RuntimeError("mid-write")))
    with pytest.raises(RuntimeError, match="mid-write"):
        write_csv(path, _measurements(6, seed=1))
    assert path.read_bytes() == before
    assert os.listdir(tmp_path) == ["data.csv"]


def test_measurements_validation_and_errors():
    m = _measurements(4)
    with pytest.raises(ValueError, match="alpha_cmd: 3 rows"):
        Measurements(m.targets, m.alpha_cmd[:3], m.m1, m.m2)
    with pytest.raises(ValueError, match="m2"):
        Measurements(m.targets, m.alpha_cmd, m.m1, m.m2[:, :1])
    e = m.errors
    np.testing.assert_array_equal(e[:, :2], m.m1 - m.targets[:, :2])
    # δφ wraps: a target at +179.9° measured at -179.9° is a 0.2° error.
    t = np.array([[0.0, 0.0, math.radians(179.9)]])
    mm_ = Measurements(
        t,
        np.zeros((1, 4)),
        [[0.0, 0.0]],
        [[math.cos(math.radians(-179.9)) * 100, math.sin(math.radians(-179.9)) * 100]],
    )
    assert math.degrees(mm_.errors[0, 2]) == pytest.approx(0.2, abs=1e-9)


# --- campaigns -----------------------------------------------------------------------------


def test_campaign_planted_errors():
    d = random_errors(np.random.default_rng(4), math.radians(0.05), 0.05, 4)
    true = Geometry.from_errors(d)
    robot = AnalyticRobot(true, NonGeometric.off())
    tracker = LaserTracker(seed=2)
    m = run_campaign(robot, tracker, CALIBRATION_PLAN, progress=False)
    nominal = Geometry.nominal()
    cmds = inverse(nominal, CALIBRATION_PLAN)
    assert np.array_equal(m.alpha_cmd, cmds)  # the controller uses the nominal model
    expected = forward(true, cmds) - CALIBRATION_PLAN
    np.testing.assert_allclose(m.true_poses - CALIBRATION_PLAN, expected, atol=1e-9, rtol=0)
    err = m.errors
    assert np.max(np.abs(err[:, 0] - expected[:, 0])) < 5 * tracker.sigma_x_mm
    assert np.max(np.abs(err[:, 1] - expected[:, 1])) < 5 * tracker.sigma_y_mm
    assert np.max(np.abs(err[:, 2] - expected[:, 2])) < 5 * tracker.sigma_phi_rad
    # The planted errors are far above the noise: this test can tell them apart.
    assert np.ptp(expected[:, 0]) > 50 * tracker.sigma_x_mm


def test_campaign_nominal_robot_is_pure_noise():
    robot = AnalyticRobot(Geometry.nominal(), NonGeometric.off())
    tracker = LaserTracker(seed=3)
    m = run_campaign(robot, tracker, CALIBRATION_PLAN, progress=False)
    np.testing.assert_allclose(m.true_poses, CALIBRATION_PLAN, atol=1e-9, rtol=0)
    err = m.errors
    assert np.max(np.abs(err[:, 0])) < 5 * tracker.sigma_x_mm
    assert np.max(np.abs(err[:, 1])) < 5 * tracker.sigma_y_mm
    assert np.max(np.abs(err[:, 2])) < 5 * tracker.sigma_phi_rad
    assert 0.5 * tracker.sigma_x_mm < np.std(err[:, 0]) < 1.5 * tracker.sigma_x_mm
    # With an ideal tracker the errors vanish.
    m0 = run_campaign(robot, LaserTracker.ideal(), CALIBRATION_PLAN, progress=False)
    assert np.max(np.abs(m0.errors)) < 1e-9


class _RecordingRobot:
    """Records every command; the pose is the nominal forward kinematics."""

    def __init__(self):
        self.geometry = Geometry.nominal()
        self.log: list[np.ndarray] = []

    def move(self, alpha_cmd):
        self.log.append(np.array(alpha_cmd))
        return forward(self.geometry, alpha_cmd)


def test_campaign_returns_home_and_uses_given_commands():
    targets = TEST_POINTS[:3]
    home = inverse(Geometry.nominal(), np.zeros(3))
    r = _RecordingRobot()
    run_campaign(r, LaserTracker.ideal(), targets, progress=False)
    assert len(r.log) == 6
    for j in range(3):
        assert np.array_equal(r.log[2 * j], home)
    r = _RecordingRobot()
    cmds = inverse(Geometry.nominal(), targets) + 1e-4
    m = run_campaign(r, LaserTracker.ideal(), targets, commands=cmds, return_home=False, progress=False)
    assert len(r.log) == 3 and np.array_equal(np.array(r.log), cmds)
    assert np.array_equal(m.alpha_cmd, cmds)
    assert np.max(np.abs(m.errors[:, :2])) > 1e-3  # the offset commands moved it off target
    # A model geometry changes the commands.
    model = Geometry.from_errors(np.full(Geometry.nominal().n_params, 1e-4))
    m = run_campaign(_RecordingRobot(), LaserTracker.ideal(), targets, model_geometry=model, progress=False)
    assert np.array_equal(m.alpha_cmd, inverse(model, targets))


# --- CLI -----------------------------------------------------------------------------------


def test_cli_measure(tmp_path, capsys):
    out = tmp_path / "data.csv"
    rc = main(["measure", "--backend", "analytic", "--no-progress", "-o", str(out)])
    assert rc == 0
    m = read_csv(out, min_rows=48)
    assert len(m) == 48
    assert np.array_equal(m.targets, CALIBRATION_PLAN)
    line = capsys.readouterr().out.strip()
    assert "48 poses" in line and "dx" in line and "dphi" in line and "\n" not in line
    # Same seed, same file.
    out2 = tmp_path / "again.csv"
    main(["measure", "--backend", "analytic", "--no-progress", "-o", str(out2)])
    assert out2.read_bytes() == out.read_bytes()


# --- any planar n-RRR (SPEC §10, §11): n angle columns, plans over the robot's workspace --------

EXAMPLE_ROBOTS = ("3rrr-120", "4rrr-asym")


def _robot_measurements(robot, n: int = 12, seed: int = 0) -> Measurements:
    """A campaign of the robot's nominal geometry with errors of a real robot's size."""
    rng = np.random.default_rng(seed)
    targets = plan("paper48", robot=robot)[:n].copy()
    targets[:, 2] = rng.normal(0, 0.01, n)
    alpha = inverse(Geometry.nominal(robot), targets)
    m1, m2 = LaserTracker(seed=seed).measure(targets + rng.normal(0, 1.0, targets.shape) * [0.05, 0.05, 1e-3])
    return Measurements(targets, alpha, m1, m2)


@pytest.mark.parametrize("name", EXAMPLE_ROBOTS)
def test_csv_round_trip_with_n_angle_columns(tmp_path, name):
    robot = shipped_robot(name)
    n = robot.n_chains
    m = _robot_measurements(robot)
    assert m.n_chains == n and m.alpha_cmd.shape == (12, n)
    write_csv(tmp_path / "m.csv", m)
    header = (tmp_path / "m.csv").read_text().splitlines()[0]
    assert header == ",".join(
        ["x_mm", "y_mm", "phi_deg"]
        + [f"alpha{c}_deg" for c in range(1, n + 1)]
        + ["m1x_mm", "m1y_mm", "m2x_mm", "m2y_mm"]
    )
    back = read_csv(tmp_path / "m.csv", robot=robot)
    for field in ("targets", "alpha_cmd", "m1", "m2"):
        assert getattr(back, field).tobytes() == getattr(m, field).tobytes(), field
    write_commands_csv(tmp_path / "c.csv", m.targets, m.alpha_cmd)
    t, a = read_commands_csv(tmp_path / "c.csv", robot=robot)
    assert t.tobytes() == m.targets.tobytes() and a.tobytes() == m.alpha_cmd.tobytes()


@pytest.mark.parametrize("written, read", [("3rrr-120", None), (None, "3rrr-120"), ("3rrr-120", "4rrr-asym")])
def test_csv_of_another_chain_count_refused_with_the_expected_header(tmp_path, written, read):
    """A 4-column file read for the 3RRR (and vice versa): one line naming the expected header."""
    desc_w, desc_r = (Geometry.nominal(shipped_robot(r) if r else paper_robot()).robot for r in (written, read))
    write_csv(tmp_path / "m.csv", _robot_measurements(desc_w))
    with pytest.raises(CSVFormatError) as info:
        read_csv(tmp_path / "m.csv", robot=desc_r)
    msg = str(info.value)
    assert "\n" not in msg and "line 1" in msg
    assert f"{desc_w.n_chains} joint-angle columns" in msg and f"has {desc_r.n_chains} chains" in msg
    assert msg.endswith("expected exactly " + ",".join(measurement_columns(desc_r.n_chains)))


def test_row_plausibility_is_checked_per_chain_of_the_robot(tmp_path):
    robot = shipped_robot("3rrr-120")
    write_csv(tmp_path / "m.csv", _robot_measurements(robot, 5))
    lines = (tmp_path / "m.csv").read_text().splitlines()
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines[:3] + [_set_cell(lines[3], 5, str(float(lines[3].split(",")[5]) + 10))] + lines[4:]))
    with pytest.raises(CSVFormatError, match=r"row 3, line 4, column 'alpha3_deg': alpha3_deg = .* from the nominal"):
        read_csv(bad, robot=robot)
    bad.write_text("\n".join(lines[:2] + [_set_cell(lines[2], 0, "400")] + lines[3:]))
    with pytest.raises(CSVFormatError, match=r"row 2, line 3.*out of reach of chain \d of robot "):
        read_csv(bad, robot=robot)


def _with_workspace(name: str, half: float, calibration_half: float, phi_half_deg: float):
    text = robot_text(shipped_robot(name)).split("[workspace]")[0]
    text += (
        f"[workspace]\nhalf_width_mm = {half}\ncalibration_half_width_mm = {calibration_half}\n"
        f"phi_half_range_deg = {phi_half_deg}\n"
    )
    return parse_robot_toml(text, "test robot")


@pytest.mark.parametrize("name", EXAMPLE_ROBOTS)
def test_plans_and_test_points_scale_with_the_workspace(name):
    small = _with_workspace(name, 40.0, 30.0, 5.0)  # half the paper's numbers
    half = np.array([0.5, 0.5, 0.5])  # x, y scale with the square, phi with the orientation range
    np.testing.assert_array_equal(test_points(small), TEST_POINTS * half)
    assert np.max(np.abs(test_points(small)[:, :2])) == 15.0
    for key in ("paper48", "varied-phi"):
        np.testing.assert_allclose(plan(key, robot=small), plan(key) * half, rtol=1e-15, atol=1e-15)
    opt = plan("optimal48", robot=small)
    assert opt.shape == (48, 3) and np.max(np.abs(opt[:, :2])) <= 30.0
    assert set(np.round(np.degrees(opt[:, 2]), 9)) <= {-1.0, 0.0, 1.0}
    # the shipped robot has the paper's workspace: the paper's plans and points
    np.testing.assert_array_equal(test_points(shipped_robot(name)), TEST_POINTS)
    np.testing.assert_array_equal(plan("varied-phi", robot=shipped_robot(name)), plan("varied-phi"))


@pytest.mark.parametrize("name", EXAMPLE_ROBOTS)
def test_campaign_and_design_of_any_robot(name):
    robot = shipped_robot(name)
    nominal = Geometry.nominal(robot)
    true = nominal.with_errors(random_errors(np.random.default_rng(4), math.radians(0.05), 0.05, robot.n_chains))
    targets = plan("paper48", robot=robot)
    m = run_campaign(AnalyticRobot(true), LaserTracker.ideal(), targets, progress=False)
    assert np.array_equal(m.alpha_cmd, inverse(nominal, targets))  # the robot's own nominal model
    assert m.alpha_cmd.shape == (48, robot.n_chains)
    np.testing.assert_allclose(m.errors, m.true_poses - targets, atol=1e-12)
    from fourrrr.measure import design_blocks, parameter_scale

    blocks = design_blocks(plan("optimal48", robot=robot), nominal)
    assert blocks.shape == (48, 3, 7 * robot.n_chains)
    assert parameter_scale(robot.n_chains).shape == (7 * robot.n_chains,)
    # the D-optimal plan of the robot's 7n parameters with phi varied is of full rank
    a = blocks.reshape(-1, 7 * robot.n_chains)
    s = np.linalg.svd(a, compute_uv=False)
    assert np.sum(s > 1e-4 * s[0]) == 7 * robot.n_chains
