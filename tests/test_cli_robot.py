"""``--robot FILE`` through the command line: a lab's 3RRR from its description file to commands.

Every command that builds or calibrates a robot takes ``--robot`` (a TOML file of SPEC §11 or a
shipped name). The chain runs on the shipped 3RRR written out as a file, as a lab would: measure ->
calibrate -> compensate; and every command refuses a malformed robot file with one line naming the key.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from fourrrr.cli import main
from fourrrr.compensation import load_compensator
from fourrrr.measure import read_commands_csv, test_points, write_targets_csv
from fourrrr.model.description import robot_text, shipped_robot

# its module fixtures are built once: the whole file runs on one pytest-xdist worker
pytestmark = pytest.mark.xdist_group("test_cli_robot")

THREE = shipped_robot("3rrr-120")
HEADER_3 = "x_mm,y_mm,phi_deg,alpha1_deg,alpha2_deg,alpha3_deg,m1x_mm,m1y_mm,m2x_mm,m2y_mm"


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """A lab's folder: its robot file (the shipped 3RRR's text), a measured campaign and a calibration."""
    d = tmp_path_factory.mktemp("lab")
    robot = d / "my-3rrr.toml"
    robot.write_text(robot_text(THREE))
    csv = d / "m.csv"
    assert main(["measure", "--robot", str(robot), "--backend", "analytic", "-o", str(csv), "--no-progress"]) == 0
    model = d / "model.json"
    assert main(["calibrate", str(csv), "--robot", str(robot), "-o", str(model)]) == 0
    return d, robot, csv, model


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err and "\n" not in err and "Traceback" not in err, err
    return err


def test_measure_writes_three_angle_columns(lab):
    _, _, csv, _ = lab
    lines = csv.read_text().splitlines()
    assert lines[0] == HEADER_3
    assert len(lines) == 1 + 48


def test_calibrate_identifies_21_parameters_and_records_the_robot(lab):
    _, _, _, model = lab
    comp = load_compensator(model)
    assert comp.geometry.robot == THREE
    assert comp.geometry.n_params == 21
    doc = json.loads(model.read_text())
    text = json.dumps(doc)
    assert THREE.sha256 in text  # the robot's content hash is in the file
    assert 'name = \\"3rrr-120\\"' in text or "3rrr-120" in text  # and its description


def test_calibrate_reports_rank_per_robot(lab, capsys):
    d, robot, csv, _ = lab
    assert main(["calibrate", str(csv), "--robot", str(robot), "-o", str(d / "again.json")]) == 0
    out = capsys.readouterr().out
    # 48 poses at phi = 0: dbeta_n, dL3_n merge with dXO_n, dYO_n, 2 per chain (SPEC §8): 21 - 6
    assert "rank 15 of 21" in out, out


def test_compensate_on_the_right_robot(lab):
    d, robot, _, model = lab
    pts = test_points(THREE)
    targets = d / "t.csv"
    write_targets_csv(targets, pts)
    cmds = d / "cmds.csv"
    assert (
        main(["compensate", "--model", str(model), "--robot", str(robot), "--targets", str(targets), "-o", str(cmds)])
        == 0
    )
    t, a = read_commands_csv(cmds, robot=THREE)
    assert a.shape == (8, 3)
    assert np.array_equal(t, pts)
    assert np.allclose(a, load_compensator(model).command(pts), rtol=0, atol=1e-15)


def test_compensate_refuses_a_model_of_another_robot(lab, capsys):
    d, _, _, model = lab
    targets = d / "t2.csv"
    write_targets_csv(targets, test_points(THREE))
    out = d / "never.csv"
    code = main(
        ["compensate", "--model", str(model), "--robot", "paper-4rrr", "--targets", str(targets), "-o", str(out)]
    )
    assert code == 2
    err = _one_line_error(capsys)
    assert "3rrr-120" in err and "paper-4rrr" in err
    assert not out.exists()


def test_compensate_refuses_targets_out_of_reach(lab, capsys):
    d, robot, _, model = lab
    targets = d / "far.csv"
    far = np.array([[0.0, 0.0, 0.0], [400.0, 0.0, 0.0]])
    write_targets_csv(targets, far)
    out = d / "far_cmds.csv"
    assert (
        main(["compensate", "--model", str(model), "--robot", str(robot), "--targets", str(targets), "-o", str(out)])
        == 2
    )
    err = _one_line_error(capsys)
    assert "row 2" in err and "chain" in err
    assert not out.exists()


def test_a_csv_of_another_robot_is_refused_naming_the_header(lab, capsys):
    d, _, csv, _ = lab
    out = d / "paper_model.json"
    assert main(["calibrate", str(csv), "--robot", "paper-4rrr", "-o", str(out)]) == 2
    err = _one_line_error(capsys)
    assert "alpha4_deg" in err  # the header the paper's robot expects
    assert not out.exists()


def test_evaluate_and_repeatability_on_the_3rrr(capsys):
    assert main(["evaluate", "--robot", "3rrr-120", "--backend", "analytic", "--dense", "5"]) == 0
    out = capsys.readouterr().out
    assert "3rrr-120" in out and "P8" in out
    assert (
        main(["repeatability", "--robot", "3rrr-120", "--backend", "analytic", "--cycles", "3", "--no-progress"]) == 0
    )
    assert "RP" in capsys.readouterr().out


def test_sensitivity_on_the_3rrr(tmp_path, capsys):
    assert main(["sensitivity", "--robot", "3rrr-120", "--grid", "5", "-o", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "dalpha_3" in out and "dalpha_4" not in out
    assert (tmp_path / "gesi_fig5.png").stat().st_size > 1000


BAD_ROBOTS = {
    "missing key": ("L2_mm = 242.0\n", "", "L2_mm"),
    "unknown key": ("mode = 1\n", "mode = 1\nfoo = 3\n", "foo"),
    "non-positive length": ("L1_mm = 245.0\n", "L1_mm = -245.0\n", "L1_mm"),
    "bad mode": ("mode = 1\n", "mode = 2\n", "mode"),
    "float mode": ("mode = 1\n", "mode = 1.0\n", "mode"),  # SPEC §11: the integer 1 or -1
    # integers Python will not convert (more than 4,300 digits) or a float cannot hold (400 digits)
    "5000-digit integer": ("L1_mm = 245.0\n", "L1_mm = 1" + "0" * 5000 + "\n", "unreadable number"),
    "400-digit integer": ("L1_mm = 245.0\n", "L1_mm = 1" + "0" * 400 + "\n", "L1_mm"),
}


@pytest.mark.parametrize("case", BAD_ROBOTS)
@pytest.mark.parametrize(
    "command",
    [
        ["measure", "-o", "{out}/m.csv"],
        ["evaluate"],
        ["repeatability", "--cycles", "2"],
        ["sensitivity", "-o", "{out}"],
        ["calibrate", "{csv}", "-o", "{out}/c.json"],
        ["compensate", "--model", "{model}", "--targets", "{csv}", "-o", "{out}/x.csv"],
        ["report", "--quick", "--out", "{out}/r"],
    ],
    ids=lambda c: c[0],
)
def test_every_command_refuses_a_malformed_robot_file(lab, tmp_path, case, command, capsys):
    _, _, csv, model = lab
    old, new, key = BAD_ROBOTS[case]
    text = robot_text(THREE)
    assert old in text
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace(old, new, 1))
    argv = [a.format(out=tmp_path, csv=csv, model=model) for a in command] + ["--robot", str(bad)]
    assert main(argv) == 2
    err = _one_line_error(capsys)
    assert key in err and "bad.toml" in err, err
    assert not any(p.suffix in (".csv", ".json", ".png") and p.name != "bad.toml" for p in tmp_path.iterdir())


def test_training_scripts_take_robot():
    for script in ("training/train_residual.py", "training/train_rl.py"):
        r = subprocess.run([sys.executable, script, "--help"], capture_output=True, text=True, timeout=120)
        assert r.returncode == 0 and "--robot" in r.stdout, r.stderr
