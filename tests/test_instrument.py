"""Instruments in their own frame (SPEC §12): files, the registration, framed models, the CLI path."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fourrrr.calibration.registration import register
from fourrrr.cli import main
from fourrrr.compensation import load_compensator
from fourrrr.compensation.framed import FramedCompensator
from fourrrr.errors import CSVFormatError, InputError, ModelFileError
from fourrrr.measure import plan, read_csv, test_points
from fourrrr.measure.instrument import (
    DEFAULT_INSTRUMENT,
    INSTRUMENT_FILES,
    Instrument,
    parse_instrument_toml,
    point_columns,
    shipped_instrument,
)
from fourrrr.measure.readings import Readings, read_readings_csv, write_readings_csv
from fourrrr.measure.setup import InstrumentSetup, Placement
from fourrrr.model import inverse
from fourrrr.model.description import DEFAULT_ROBOT
from fourrrr.model.geometry import Geometry

pytestmark = pytest.mark.xdist_group("test_instrument")

NOMINAL = Geometry.nominal(DEFAULT_ROBOT)
GOOD = """name = "t"
frame = "instrument"
sigma_mm = [0.001, 0.001]
[[points]]
uv_mm = [0.0, 0.0]
[[points]]
uv_mm = [100.0, 0.0]
"""


@pytest.mark.parametrize(
    ("text", "names"),
    [
        (GOOD.replace('name = "t"\n', ""), "missing key 'name'"),
        (GOOD + "colour = 1\n", "unknown key 'colour'"),
        (GOOD.replace('"instrument"', '"lab"'), "frame: expected one of"),
        (GOOD.replace("[0.001, 0.001]", "[0.0, 0.001]"), r"sigma_mm \(x\): must be a positive σ"),
        (GOOD.replace("[0.001, 0.001]", "[0.001, nan]"), r"sigma_mm\[1\]: must be finite"),
        (GOOD.replace("[0.001, 0.001]", "[0.001, -1e-3]"), r"sigma_mm \(y\)"),
        (GOOD.replace("[100.0, 0.0]", "[0.5, 0.0]"), r"points\[2\]: uv_mm is 0.5 mm from points\[1\]"),
        (GOOD.replace("[100.0, 0.0]", "[100.0]"), r"points\[2\].uv_mm: expected two numbers"),
        (GOOD.replace("[100.0, 0.0]", "[5000.0, 0.0]"), r"points\[2\].uv_mm: .* more than 1000 mm"),
        (GOOD.replace("[100.0, 0.0]", "[1" + "0" * 400 + ", 0.0]"), r"points\[2\].uv_mm\[0\]: must be finite"),
        (GOOD.replace("uv_mm = [100.0, 0.0]", "xy_mm = [100.0, 0.0]"), r"points\[2\]: unknown key 'xy_mm'"),
        (GOOD.split("[[points]]")[0], "missing key 'points'"),
        (GOOD.split("[[points]]")[0] + "points = []\n", "an instrument reads 1 to 16 points, got 0"),
        (
            GOOD.split("[[points]]")[0] + "".join(f"[[points]]\nuv_mm = [{10.0 * k}, 0.0]\n" for k in range(17)),
            "an instrument reads 1 to 16 points, got 17",
        ),
        ("name = [", "not valid TOML"),
    ],
)
def test_a_bad_instrument_file_is_refused_in_one_line_naming_the_key(text, names):
    with pytest.raises(InputError, match=names) as exc:
        parse_instrument_toml(text, "instrument file lab.toml")
    assert "\n" not in str(exc.value) and str(exc.value).startswith("instrument file lab.toml: ")


def test_the_shipped_instruments_and_the_default():
    assert set(INSTRUMENT_FILES) >= {"paper-tracker", "tracker-1smr", "tracker-2smr", "camera-3marker"}
    assert DEFAULT_INSTRUMENT.paper_layout and DEFAULT_INSTRUMENT.sigma_mm == (1.048e-3, 1.071e-3)
    assert point_columns(DEFAULT_INSTRUMENT) == ("m1x_mm", "m1y_mm", "m2x_mm", "m2y_mm")
    assert point_columns(shipped_instrument("camera-3marker"))[-2:] == ("p3x_mm", "p3y_mm")
    for name in INSTRUMENT_FILES:  # a written file reads back as the same instrument
        inst = shipped_instrument(name)
        assert parse_instrument_toml(inst.to_toml()) == inst


def test_the_default_instrument_reads_todays_files_bit_for_bit(lab):
    path = lab / "base.csv"
    m = read_csv(path)
    r = read_readings_csv(path)
    same = r.as_measurements()
    for a, b in ((m.targets, same.targets), (m.alpha_cmd, same.alpha_cmd), (m.m1, same.m1), (m.m2, same.m2)):
        assert np.array_equal(a, b)


def test_a_csv_of_another_instrument_is_refused_naming_its_columns(tmp_path):
    r = _readings(shipped_instrument("camera-3marker"), Placement(1.0, 1500.0, -400.0), "paper48")
    path = tmp_path / "cam.csv"
    write_readings_csv(path, r)
    with pytest.raises(
        CSVFormatError, match="point columns of instrument 'tracker-2smr' .* are p1x_mm,p1y_mm,p2x_mm,p2y_mm"
    ):
        read_readings_csv(path, instrument=shipped_instrument("tracker-2smr"))
    back = read_readings_csv(path, instrument=shipped_instrument("camera-3marker"))
    assert np.array_equal(back.points, r.points)


def _readings(instrument, placement, plan_name, uv=None, robot_geometry=NOMINAL):
    """Noise-free readings of a robot (default the nominal one) by ``instrument`` at ``placement``."""
    targets = plan(plan_name)
    alpha = inverse(NOMINAL, targets)
    from fourrrr.model import forward

    poses = forward(robot_geometry, alpha, initial=targets)
    setup = InstrumentSetup(instrument, placement, uv)
    return Readings(targets, alpha, setup.points_of(poses), instrument, poses)


@settings(max_examples=25, deadline=None)
@given(theta_deg=st.floats(0.0, 360.0), dist_mm=st.floats(0.0, 5000.0), bearing=st.floats(0.0, 2 * math.pi))
def test_the_frame_is_found_from_any_start(theta_deg, dist_mm, bearing):
    """Any angle, any distance: the registration starts from the data, never from a guess."""
    inst = shipped_instrument("tracker-2smr")
    placement = Placement(math.radians(theta_deg), dist_mm * math.cos(bearing), dist_mm * math.sin(bearing))
    uv = ((1.5, -2.0), (101.0, 2.5))
    reg = register(_readings(inst, placement, "varied-phi", uv), NOMINAL)
    # noise-free: recovered to far below a micron (the mounts' prior pulls by nanometres)
    assert abs(math.remainder(reg.placement.theta_rad - placement.theta_rad, 2 * math.pi)) < 1e-8
    assert math.hypot(reg.placement.tx_mm - placement.tx_mm, reg.placement.ty_mm - placement.ty_mm) < 1e-4
    assert np.max(np.abs(reg.setup.uv - np.array(uv))) < 1e-4  # phi varied: the mounts are seen
    assert not any(reg.held)


def test_the_report_states_the_gauge_and_holds_what_the_plan_cannot_see():
    inst = shipped_instrument("tracker-2smr")
    uv = ((1.5, -2.0), (101.0, 2.5))
    reg = register(_readings(inst, Placement(2.4, -1200.0, 1600.0), "paper48", uv), NOMINAL)
    text = reg.report()
    assert "gauge:" in text and "left to the geometric parameters" in text
    assert all(reg.held) and "held at nominal" in text  # phi = 0 throughout: the mounts' shift is T's
    poses = reg.poses_of(_readings(inst, Placement(2.4, -1200.0, 1600.0), "paper48", uv).points)
    targets = plan("paper48")
    # held or not, the registered poses are the nominal robot's to within the held offset's rotation
    assert np.max(np.abs(poses[:, :2] - targets[:, :2])) < 1e-6


def test_three_points_over_determine_the_pose():
    inst = shipped_instrument("camera-3marker")
    r = _readings(inst, Placement(-2.0, 2500.0, 300.0), "varied-phi", ((-41.0, -28.0), (42.0, -31.0), (1.0, 51.5)))
    reg = register(r, NOMINAL)
    assert np.max(np.abs(reg.poses_of(r.points) - r.true_poses)) < 1e-6


def test_a_file_that_fits_no_rigid_frame_is_refused():
    inst = shipped_instrument("tracker-2smr")
    r = _readings(inst, Placement(0.3, 2000.0, 0.0), "paper48")
    pts = np.array(r.points)
    pts[:, [0, 1]] = pts[:, [1, 0]]  # points out of order
    from fourrrr.errors import CalibrationError

    with pytest.raises(CalibrationError, match="point"):
        register(Readings(r.targets, r.alpha_cmd, pts, inst), NOMINAL)


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """A lab's two-reflector tracker 2 m away turned 140°, through the CLI, and the same robot in the base frame."""
    d = tmp_path_factory.mktemp("instrument-lab")
    common = ["--robot-seed", "3", "--backend", "analytic", "--no-progress"]
    place = ["--instrument", "tracker-2smr", "--placement", "140,-1200,1600"]
    assert main(["measure", *common, *place, "-o", str(d / "lab.csv")]) == 0
    assert main(["calibrate", str(d / "lab.csv"), "--instrument", "tracker-2smr", "-o", str(d / "lab.json")]) == 0
    assert main(["measure", *common, "-o", str(d / "base.csv")]) == 0
    assert main(["calibrate", str(d / "base.csv"), "-o", str(d / "base.json")]) == 0
    return d


def test_a_framed_model_records_its_instrument_and_commands_in_its_frame(lab, capsys):
    from fourrrr.measure import read_commands_csv, write_targets_csv
    from fourrrr.measure.setup import simulated_setup
    from fourrrr.robots.presets import make_robot

    comp = load_compensator(lab / "lab.json")
    assert isinstance(comp, FramedCompensator) and comp.instrument == shipped_instrument("tracker-2smr")
    truth = simulated_setup(shipped_instrument("tracker-2smr"), 0, "140,-1200,1600")
    reg = comp.registration
    assert abs(math.degrees(reg.placement.theta_rad) - 140.0) < 0.1  # the robot's own rotation is the rest
    # the compensated robot puts the tool point on targets given in the instrument's frame
    p = test_points()
    targets = truth.tool_points(p)
    write_targets_csv(lab / "t.csv", targets)
    assert (
        main(
            ["compensate", "--model", str(lab / "lab.json"), "--targets", str(lab / "t.csv"), "-o", str(lab / "c.csv")]
        )
        == 0
    )
    assert "targets in the frame of instrument 'tracker-2smr'" in capsys.readouterr().out
    _, alpha = read_commands_csv(lab / "c.csv")
    write_targets_csv(lab / "tb.csv", p)
    assert (
        main(
            [
                "compensate",
                "--model",
                str(lab / "base.json"),
                "--targets",
                str(lab / "tb.csv"),
                "-o",
                str(lab / "cb.csv"),
            ]
        )
        == 0
    )
    _, alpha_b = read_commands_csv(lab / "cb.csv")

    def tool_error(commands, base_frame: bool) -> float:
        robot = make_robot("paper", backend="analytic", robot_seed=3)
        home = inverse(NOMINAL, np.zeros(3))
        err = []
        for a, t, pb in zip(commands, targets, p, strict=True):
            robot.move(home)
            pose = np.asarray(robot.move(a))
            got = pose[:2] - pb[:2] if base_frame else truth.tool_points(pose[None])[0, :2] - t[:2]
            err.append(np.hypot(*got))
        return float(np.sqrt(np.mean(np.square(err))))

    framed_um, base_um = tool_error(alpha, False) * 1e3, tool_error(alpha_b, True) * 1e3
    assert framed_um <= 1.1 * base_um + 2.0, (framed_um, base_um)  # the frame and mounts cost nothing


def test_a_model_is_refused_with_another_instruments_file(lab, capsys):
    with pytest.raises(ModelFileError, match="calibrated with instrument 'tracker-2smr'"):
        load_compensator(lab / "lab.json", instrument=shipped_instrument("camera-3marker"))
    assert (
        main(
            [
                "compensate",
                "--model",
                str(lab / "base.json"),
                "--instrument",
                "tracker-2smr",
                "--targets",
                "tests/data/targets.csv",
                "-o",
                str(lab / "x.csv"),
            ]
        )
        == 2
    )
    assert "not 'tracker-2smr'" in capsys.readouterr().err
    assert not (lab / "x.csv").exists()


def test_a_frame_turned_past_180_degrees_gives_targets_of_the_base_range():
    """An instrument turned 200°: a target's phi in its frame is near 200°; in the base frame it is near 0."""
    inst = shipped_instrument("tracker-2smr")
    uv = ((1.5, -2.0), (101.0, 2.5))
    placement = Placement(math.radians(200.0), -2900.0, 800.0)
    reg = register(_readings(inst, placement, "varied-phi", uv), NOMINAL)
    p = test_points()
    back = reg.targets_to_base(InstrumentSetup(inst, placement, uv).tool_points(p))
    assert np.max(np.abs(back - p)) < 1e-4


@pytest.mark.parametrize("name", ["tracker-2smr", "camera-3marker"])
def test_the_pose_sigma_of_an_instrument_is_its_poses_scatter(name):
    """σ as data: the pose σ every fit weighs by is the scatter of the poses the instrument's points give
    (Monte Carlo of its own noise through the registration's pose estimate, within sampling error)."""
    from fourrrr.calibration.registration import Registration
    from fourrrr.measure.setup import SimulatedInstrument, pose_sigma

    inst = shipped_instrument(name)
    setup = InstrumentSetup(inst, Placement(0.7, 1800.0, -300.0))
    poses = np.tile(np.array([[12.0, -7.0, 0.02]]), (4000, 1))
    got = Registration(setup).poses_of(SimulatedInstrument(setup, seed=5).measure_points(poses))
    scatter = np.std(got - poses, axis=0)
    expected = pose_sigma(inst)
    assert expected is not None
    assert np.allclose(scatter, expected, rtol=0.06), (scatter, expected)  # 4000 draws: σ to ±2.2 % (1 s.e.)
    assert pose_sigma(DEFAULT_INSTRUMENT) is None  # the paper's tracker keeps the shipped models' weights
    one = pose_sigma(shipped_instrument("tracker-1smr"))
    assert one is not None and np.isinf(one[2])


def test_a_file_sigma_far_below_the_repeats_is_named():
    from types import SimpleNamespace

    from fourrrr.calibration.registration import sigma_against_repeats

    inst = shipped_instrument("tracker-2smr")  # σ 1.2 µm
    rep = SimpleNamespace(sigma_mm_mm_rad=np.array([4.5e-3, 3.9e-3, 1e-5]))
    assert "below a third of the repeats' scatter" in sigma_against_repeats(inst, rep)
    ok = sigma_against_repeats(inst, SimpleNamespace(sigma_mm_mm_rad=np.array([2e-3, 2e-3, 1e-5])))
    assert ok is not None and "check sigma_mm" not in ok and "1.2 µm" in ok
    assert sigma_against_repeats(inst, None) is None


def test_one_point_is_calibrated_on_positions_and_holds_what_it_cannot_see(tmp_path, capsys):
    """K = 1: no orientation; the fit uses the positions alone, holds what they cannot see, and the tool
    point lands within 1.5x of the two-point calibration of the same robot."""
    from fourrrr.compensation.calibrate import calibrate, registered_measurements
    from fourrrr.measure.readings import run_instrument_campaign
    from fourrrr.measure.setup import SimulatedInstrument, draw_setup
    from fourrrr.robots.presets import make_robot

    common = ["--robot-seed", "3", "--backend", "analytic", "--no-progress", "--instrument", "tracker-1smr"]
    assert main(["measure", *common, "-o", str(tmp_path / "one.csv")]) == 0
    capsys.readouterr()
    assert (
        main(["calibrate", str(tmp_path / "one.csv"), "--instrument", "tracker-1smr", "-o", str(tmp_path / "one.json")])
        == 0
    )
    out = capsys.readouterr().out
    assert "dphi not measured" in out and "unidentifiable combinations" in out
    comp = load_compensator(tmp_path / "one.json")
    rank = int(out.split("rank ")[1].split()[0])
    assert rank < 20  # fewer than the two-point campaign's 20: what phi showed is held
    errors = {}
    for name in ("tracker-1smr", "tracker-2smr"):
        inst = shipped_instrument(name)
        setup = draw_setup(inst, [3, 7])
        robot = make_robot("paper", backend="analytic", robot_seed=3)
        r = run_instrument_campaign(robot, SimulatedInstrument(setup, seed=[0, 1]), plan("paper48"), progress=False)
        m, reg = registered_measurements(r, NOMINAL)
        c = FramedCompensator(
            calibrate(m.targets, m.alpha_cmd, m.measured_poses, "geometric+idw", NOMINAL, sigma=m.sigma), inst, reg
        )
        p = test_points()
        targets = setup.tool_points(p)
        home = inverse(NOMINAL, np.zeros(3))
        err = []
        for a, t in zip(c.command(targets), targets, strict=True):
            robot.move(home)
            err.append(np.hypot(*(setup.tool_points(np.asarray(robot.move(a))[None])[0, :2] - t[:2])))
        errors[name] = float(np.sqrt(np.mean(np.square(err))))
    assert errors["tracker-1smr"] <= 1.5 * errors["tracker-2smr"], errors
    assert comp.instrument.n_points == 1


def test_the_learned_model_trains_in_the_instruments_frame(lab, capsys):
    """train_residual.py --measurements --instrument: registered like calibrate, saved as a framed model
    that puts the tool point on instrument-frame targets better than geometric + IDW does."""
    from fourrrr.measure.setup import simulated_setup
    from fourrrr.robots.presets import make_robot
    from fourrrr.studies.train_residual import cli

    out = lab / "mlp.json"
    fast = ["--epochs", "150", "--ensemble", "1", "--harmonics", "4", "--no-select", "--no-progress"]
    assert cli(["--measurements", str(lab / "lab.csv"), "--instrument", "tracker-2smr", "-o", str(out), *fast]) == 0
    assert "registered on 48 rows" in capsys.readouterr().out
    mlp = load_compensator(out)
    assert isinstance(mlp, FramedCompensator) and mlp.kind == "residual-mlp"
    truth = simulated_setup(shipped_instrument("tracker-2smr"), 0, "140,-1200,1600")
    targets = truth.tool_points(test_points())
    home = inverse(NOMINAL, np.zeros(3))

    def tool_rms(comp) -> float:
        robot = make_robot("paper", backend="analytic", robot_seed=3)
        err = []
        for a, t in zip(comp.command(targets), targets, strict=True):
            robot.move(home)
            err.append(np.hypot(*(truth.tool_points(np.asarray(robot.move(a))[None])[0, :2] - t[:2])))
        return float(np.sqrt(np.mean(np.square(err))))

    learned, idw = tool_rms(mlp), tool_rms(load_compensator(lab / "lab.json"))
    assert learned < 0.5 * idw, (learned, idw)  # the reducers' error is learned in the instrument's frame too
    # without --measurements the simulator's campaign is read by the instrument in a drawn setup, and the
    # table scores the tool point in its frame
    sim = ["--instrument", "tracker-2smr", "--setup-seed", "3", "--backend", "analytic", "-o", str(lab / "sim.json")]
    assert cli([*sim, *fast]) == 0
    printed = capsys.readouterr().out
    assert "registered on 48 rows" in printed and "simulated setup (the truth a lab does not know)" in printed
    assert "True pose errors of the tool point in the frame of instrument 'tracker-2smr'" in printed
    assert "Same, as instrument 'tracker-2smr' read them" in printed
    assert isinstance(load_compensator(lab / "sim.json"), FramedCompensator)


def test_a_trackers_sigma_reaches_the_fits_it_measures_for():
    """LaserTracker(sigma_x_mm=...) is data: its campaign carries the pose σ, and the identification's
    parameter σ scales with it (a 5 µm tracker: 5 / 1.06 of the paper tracker's, the same plan)."""
    from fourrrr.calibration import identify
    from fourrrr.measure import FIT_WEIGHT_SIGMA_MM, LaserTracker, run_campaign
    from fourrrr.robots.presets import make_robot

    robot = make_robot("paper", backend="analytic", robot_seed=1)
    m_paper = run_campaign(robot, LaserTracker(seed=[0, 1]), plan("varied-phi"), progress=False)
    m_five = run_campaign(robot, LaserTracker(5e-3, 5e-3, seed=[0, 1]), plan("varied-phi"), progress=False)
    assert m_paper.sigma is None  # the paper's tracker: the shipped models' weights, bit for bit
    assert m_five.sigma is not None and np.allclose(m_five.sigma, [5e-3, 5e-3, math.sqrt(2) * 5e-3 / 100.0])
    std_paper = identify(m_paper.targets, m_paper.alpha_cmd, m_paper.measured_poses).identifiability.std
    five = identify(m_five.targets, m_five.alpha_cmd, m_five.measured_poses, sigma=m_five.sigma)
    ratio = five.identifiability.std / std_paper
    assert np.allclose(ratio[np.isfinite(ratio)], 5e-3 / FIT_WEIGHT_SIGMA_MM, rtol=0.02)
    assert m_five.subset([0, 1]).sigma is m_five.sigma or np.array_equal(m_five.subset([0, 1]).sigma, m_five.sigma)


def _rms_of(out: str, label: str) -> float:
    """The RMS |δxy| [mm] of ``label``'s row of the first table in an evaluate printout."""
    row = next(line for line in out.splitlines() if line.startswith(label))
    return float(row[len(label) :].split()[-2] if "/" in row.split()[-1] else row.split()[-1])


def test_evaluate_runs_a_labs_setup_end_to_end(capsys):
    """fourrrr evaluate --instrument: every method through the registration, scored at the tool point in
    the instrument's frame, as accurate as in the base frame (the same robot, the same moves)."""
    common = ["--robot-seed", "2", "--backend", "analytic", "--dense", "3"]
    assert main(["evaluate", *common]) == 0
    base = capsys.readouterr().out
    assert main(["evaluate", *common, "--instrument", "tracker-2smr", "--placement", "200,-2900,800"]) == 0
    lab = capsys.readouterr().out
    assert "true tool-point errors in the frame of instrument 'tracker-2smr'" in lab and "gauge:" in lab
    for label in ("ours: geometric + IDW", "ours: geometric"):
        assert _rms_of(lab, label) <= 1.1 * _rms_of(base, label), label


def test_repeatability_with_an_instrument_reads_its_tool_point(capsys):
    """ISO 9283 with a lab's instrument: RP is a scatter, the same whatever frame reads it (the same
    robot, moves and noise seeds: within the instruments' noise difference); one point reads no RP_phi."""
    common = ["repeatability", "--backend", "analytic", "--cycles", "5", "--no-progress", "--sensor", "tracker"]
    assert main(common) == 0
    base = capsys.readouterr().out
    assert main([*common, "--instrument", "tracker-1smr"]) == 0
    lab = capsys.readouterr().out
    assert "read by instrument 'tracker-1smr'" in lab and "not read" in lab

    def rp(out: str) -> np.ndarray:
        rows = [line for line in out.splitlines() if line.startswith("P") and "±" in line]
        return np.array([float(r.split()[1]) + float(r.split()[3]) for r in rows])

    # RP = l + 3S [mm]: the servos' scatter (~5 µm) dominates the 1.05 / 1.2 µm of the two instruments
    assert np.allclose(rp(lab), rp(base), atol=5e-3)


def test_the_accuracy_study_runs_in_an_instruments_frame():
    """The accuracy study read by a lab's instrument: every method (the floor too) fitted through the
    registration and scored at the tool point in its frame; the floor sits at the oracle's level there
    as in the base frame, and the geometric calibration far above it (the reducers' error)."""
    from dataclasses import asdict

    from fourrrr.compensation.residual_mlp import Hyperparameters
    from fourrrr.studies.accuracy import run_case
    from fourrrr.studies.accuracy_summary import FLOOR, ORACLE

    train = {**asdict(Hyperparameters()), "epochs": 50, "ensemble": 1, "select": False, "harmonics": 4}
    kw = {"desc": DEFAULT_ROBOT, "preset": "paper", "backend": "analytic", "repeats": 1, "training": train}
    lab = run_case(1, 0, "paper48", instrument=shipped_instrument("tracker-2smr"), **kw)["methods"]
    floor, oracle, geo = (lab[k]["held_single_um"] for k in (FLOOR, ORACLE, "geometric"))
    assert oracle <= floor <= 3.0 * oracle + 1.0, (oracle, floor)  # µm: the floor is the data's, not the frame's
    assert geo > 10.0 * floor, (geo, floor)


def test_a_one_point_models_phi_sigma_is_not_a_number(tmp_path, capsys):
    """K = 1 reads no orientation: the learned model's predictive σ of φ had a value no data stood behind
    (0.088° on a one-reflector campaign); now it is NaN where the model is asked (its compensator and
    ``compensate --sigma``), and x, y keep theirs."""
    from fourrrr.measure import write_targets_csv
    from fourrrr.measure.setup import simulated_setup
    from fourrrr.studies.train_residual import cli

    common = ["--backend", "analytic", "--no-progress", "--instrument", "tracker-1smr", "--setup-seed", "1"]
    assert main(["measure", *common, "-o", str(tmp_path / "one.csv")]) == 0
    fast = ["--epochs", "150", "--ensemble", "1", "--harmonics", "4", "--no-select", "--no-progress"]
    out = tmp_path / "one.json"
    assert (
        cli(["--measurements", str(tmp_path / "one.csv"), "--instrument", "tracker-1smr", "-o", str(out), *fast]) == 0
    )
    comp = load_compensator(out)
    sigma = comp.predict_sigma(test_points(), frame="base")
    assert np.isnan(sigma[:, 2]).all() and np.all(np.isfinite(sigma[:, :2]) & (sigma[:, :2] > 0))
    targets = simulated_setup(shipped_instrument("tracker-1smr"), 1).tool_points(test_points())
    write_targets_csv(tmp_path / "t.csv", targets)
    capsys.readouterr()
    argv = ["compensate", "--model", str(out), "--targets", str(tmp_path / "t.csv"), "-o", str(tmp_path / "c.csv")]
    assert main([*argv, "--sigma", str(tmp_path / "s.csv")]) == 0
    rows = (tmp_path / "s.csv").read_text().splitlines()[1:]
    assert len(rows) == 8 and all(r.split(",")[5] == "nan" for r in rows)


def test_the_learning_curve_runs_in_an_instruments_frame(tmp_path, capsys):
    """train_residual.py --learning-curve --instrument: the accuracy study over the budgets, every campaign
    read by the instrument in a setup drawn per robot, every error the tool point's in its frame (it was
    refused: the learning curve read with the paper's tracker only)."""
    import json

    from fourrrr.studies.train_residual import cli

    png = tmp_path / "curve.png"
    args = ["--learning-curve", "--curve-seeds", "1", "--curve-budgets", "24", "--epochs", "100", "--ensemble", "2"]
    args += ["--backend", "analytic", "--instrument", "tracker-2smr", "--curve-png", str(png), "--no-progress"]
    assert cli(args) == 0
    table = (tmp_path / "curve.md").read_text()
    assert "1 run (robots × noise seeds)" in table
    assert "of the tool point in the frame of instrument 'tracker-2smr'" in table
    study = json.loads((tmp_path / "curve.study.json").read_text())
    assert study["config"]["instrument"] == "tracker-2smr"


# any text, and text made mostly of what a TOML string must escape
NAMES = st.one_of(st.text(max_size=40), st.text(st.sampled_from('"\\\x00\t\n\x1f\x7f a'), max_size=12))


@settings(max_examples=40, deadline=None)
@given(st.sampled_from(sorted(INSTRUMENT_FILES)), NAMES.filter(str.strip))
def test_a_written_instrument_reads_back_whatever_its_name(name, label):
    """Any name the parser accepts (quotes, backslashes, control characters, DEL: TOML's forbidden
    ones escaped) is read back from the instrument's own TOML, and so survives a pickle (a study's
    worker gets the instrument that way)."""
    inst = shipped_instrument(name)
    named = Instrument(label, inst.frame, inst.sigma_mm, inst.points)
    back = parse_instrument_toml(named.to_toml())
    assert back == named and back.name == label and back.points == named.points
    assert pickle.loads(pickle.dumps(named)).name == label
