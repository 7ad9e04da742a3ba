"""training/train_residual.py end to end, tiny, in subprocesses writing into tmp_path."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import pytest

# its module fixtures are built once: the whole file runs on one pytest-xdist worker
pytestmark = pytest.mark.xdist_group("test_train_residual")

pytest.importorskip("torch")

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "training" / "train_residual.py"
TINY = [
    "--backend",
    "analytic",
    "--epochs",
    "60",
    "--ensemble",
    "2",
    "--hidden",
    "4",
    "--harmonics",
    "6",
    "--no-progress",
]


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, cwd=ROOT, timeout=120)


def test_story_then_csv_and_same_bytes(tmp_path):
    out1, out2 = tmp_path / "a.json", tmp_path / "b.json"
    r = _run(*TINY, "--out", str(out1))
    assert r.returncode == 0, r.stderr
    assert "MLP structured" in r.stdout and "paper (lin.+IDW)" in r.stdout
    # the weights are content-addressed: <stem>-<hash>.pt beside <stem>.json
    weights = lambda p: sorted(p.parent.glob(f"{p.stem}-*.pt"))  # noqa: E731
    assert out1.exists() and len(weights(out1)) == 1
    r = _run(*TINY, "--out", str(out2))
    assert r.returncode == 0, r.stderr
    h = lambda p: hashlib.sha256(p.read_bytes()).hexdigest()  # noqa: E731
    assert h(weights(out1)[0]) == h(weights(out2)[0])

    csv = tmp_path / "lab.csv"
    subprocess.run(
        [sys.executable, "-m", "fourrrr.cli", "measure", "-o", str(csv), "--backend", "analytic", "--no-progress"],
        check=True,
        cwd=ROOT,
        capture_output=True,
    )
    r = _run(*TINY, "--measurements", str(csv), "--out", str(tmp_path / "lab.json"))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "lab.json").exists()


def test_help_lists_documented_arguments():
    r = _run("--help")
    assert r.returncode == 0
    for flag in ("--budget", "--measurements", "--out", "--epochs", "--learning-curve"):
        assert flag in r.stdout


def test_malformed_csv_is_one_line_and_writes_nothing(tmp_path):
    bad = tmp_path / "lab.csv"
    bad.write_text("x_mm,y_mm,phi_deg\n1,2,0\n")
    out = tmp_path / "m.json"
    r = _run("--measurements", str(bad), "--out", str(out), "--no-progress")
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "alpha1_deg" in r.stderr and "line 1" in r.stderr
    assert not out.exists() and not out.with_suffix(".pt").exists()


@pytest.fixture(scope="module")
def lab_lines(tmp_path_factory) -> list[str]:
    """A clean 48-pose campaign CSV of the embedded robot (analytic backend), as lines."""
    csv = tmp_path_factory.mktemp("lab") / "lab.csv"
    subprocess.run(
        [sys.executable, "-m", "fourrrr.cli", "measure", "-o", str(csv), "--backend", "analytic", "--no-progress"],
        check=True,
        cwd=ROOT,
        capture_output=True,
    )
    return csv.read_text().splitlines()


def _refused(tmp_path: Path, *args: str) -> str:
    """Run the script into an empty folder; assert exit 2, one line on stderr, no file written. Returns it."""
    out = tmp_path / "out" / "m.json"
    out.parent.mkdir()
    r = _run(*args, "--out", str(out), "--no-progress")
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    err = r.stderr.strip()
    assert err.count("\n") == 0 and err.startswith("train_residual.py: error: "), err
    assert not any(out.parent.iterdir())
    return err


@pytest.mark.parametrize("rows", [1, 19])
def test_too_few_poses_are_refused(tmp_path, lab_lines, rows):
    csv = tmp_path / "few.csv"
    csv.write_text("\n".join(lab_lines[: rows + 1]) + "\n")
    err = _refused(tmp_path, "--measurements", str(csv))
    assert f"{csv}: {rows} pose" in err and "fewer than the 20 identifiable parameters" in err
    assert "at least 20 poses" in err


def test_poses_that_cannot_determine_the_mlp_reidentification_are_refused(tmp_path):
    """30 poses calibrate the geometry (>= 20) but give 90 equations for the structured MLP's
    20 + 4 × 24 unknowns at 12 harmonics asked for (--no-select): refused before any campaign is run.
    (With the default --select the capacity follows the poses: see the 5RRR and 6RRR below.)"""
    err = _refused(tmp_path, "--backend", "analytic", "--budget", "30", "--no-select", "--harmonics", "12")
    assert "30 poses give 90 equations, fewer than the 116 unknowns" in err and "at least 39 poses" in err
    assert "or lower --harmonics" in err


def _candidate_unknowns(name: str, chains: int) -> int:
    """A linear candidate's joint-error unknowns: 2 per harmonic per chain, and one per chain for the
    backlash column (``+backlash``)."""
    h = int(name.split("-h")[1].split()[0].removesuffix("+backlash"))
    return chains * (2 * h + int("+backlash" in name))


@pytest.mark.slow
@pytest.mark.parametrize("ring, chains", [("5rrr-ring", 5), ("6rrr-ring", 6)])
def test_a_5rrr_and_a_6rrr_train_from_48_poses_with_no_capacity_option(tmp_path, ring, chains):
    """The default capacity follows the poses and chains: no --harmonics needed; no candidate of the
    cross-validation has more unknowns than 47 targets' equations (3 × 47 = 141); the structured
    model beats the paper's method, which on the 6RRR gives no robot that assembles (said, not fatal)."""
    from fourrrr.calibration import identifiable_parameters
    from fourrrr.compensation import load_compensator
    from fourrrr.measure import plan
    from fourrrr.model.description import load_robot

    out = tmp_path / f"{ring}.json"
    robot = ROOT / "tests" / "data" / f"{ring}.toml"
    tiny = [a for a in TINY if a not in ("--harmonics", "6")]
    r = _run(*tiny, "--robot", str(robot), "--out", str(out))
    assert r.returncode == 0, r.stderr[-3000:]
    rms = {}
    for line in r.stdout.split("True pose errors on the 8 held-out points")[1].splitlines()[3:10]:
        cells = line.split()
        if cells and cells[0] in ("paper", "MLP"):
            rms[" ".join(cells[:2])] = float(cells[-2])
    assert rms["MLP structured"] < rms.get("paper (lin.+IDW)", float("inf"))
    if "paper (lin.+IDW)" not in rms:
        assert "paper (lin.+IDW): not fitted" in r.stderr and "cannot be assembled" in r.stderr
    desc = load_robot(str(robot))
    cv = load_compensator(out, robot=desc).meta["training"]["cross_validation"]
    p = identifiable_parameters(plan("paper48", robot=desc), desc)
    for c in cv["curve"]:
        if "-h" in c["candidate"]:
            assert p + _candidate_unknowns(c["candidate"], chains) <= 3 * 47, c["candidate"]


def test_an_outlier_row_is_refused(tmp_path, lab_lines):
    j = lab_lines[0].split(",").index("m1x_mm")
    cells = lab_lines[17].split(",")
    cells[j] = repr(float(cells[j]) + 1.0)
    csv = tmp_path / "bad.csv"
    csv.write_text("\n".join(lab_lines[:17] + [",".join(cells)] + lab_lines[18:]) + "\n")
    err = _refused(tmp_path, "--measurements", str(csv))
    assert f"{csv}: 1 measured pose of 48 disagrees" in err and "row 17 (x_mm=-20, y_mm=-20, phi_deg=0)" in err


def test_another_robot_end_to_end(tmp_path):
    """``--robot 3rrr-120``: its own campaign, Table V on its own P1..P8, and a model that records it."""
    from fourrrr.compensation import load_compensator, recorded_robot
    from fourrrr.model.description import shipped_robot

    out = tmp_path / "three.json"
    r = _run(*TINY, "--robot", "3rrr-120", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert "campaign (3rrr-120," in r.stdout and "MLP structured" in r.stdout and "paper (lin.+IDW)" in r.stdout
    assert recorded_robot(out) == shipped_robot("3rrr-120")
    assert load_compensator(out, robot=shipped_robot("3rrr-120")).geometry.n_chains == 3

    csv = tmp_path / "three.csv"  # a lab's 3RRR campaign: three angle columns
    cmd = [sys.executable, "-m", "fourrrr.cli", "measure", "-o", str(csv), "--backend", "analytic", "--no-progress"]
    subprocess.run([*cmd, "--robot", "3rrr-120"], check=True, cwd=ROOT, capture_output=True)
    r = _run(*TINY, "--measurements", str(csv), "--robot", "3rrr-120", "--out", str(tmp_path / "lab.json"))
    assert r.returncode == 0, r.stderr
    assert recorded_robot(tmp_path / "lab.json") == shipped_robot("3rrr-120")
    err = _refused(tmp_path, "--measurements", str(csv))  # read as the paper's 4RRR: the header is not its
    assert "alpha4_deg" in err


@pytest.mark.parametrize(
    "text, needle",
    [("name = 'x'\n", "missing key 'chains'"), ("[[chains]\n", "not valid TOML")],
)
def test_a_bad_robot_file_is_one_line_before_any_work(tmp_path, text, needle):
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    err = _refused(tmp_path, "--robot", str(bad))
    assert str(bad) in err and needle in err


def test_the_learning_curve_writes_its_table_figures_and_summary(tmp_path, capsys):
    """``--learning-curve`` on one robot and one small budget: the study's table, its figures and the
    compact summary the docs render from, whose figures are the table's."""
    import json

    from fourrrr.studies.train_residual import cli

    png = tmp_path / "curve.png"
    args = ["--learning-curve", "--curve-seeds", "1", "--curve-budgets", "24", "--epochs", "100", "--ensemble", "2"]
    assert cli([*args, "--backend", "analytic", "--curve-png", str(png), "--no-progress"]) == 0
    summary = json.loads((tmp_path / "curve_summary.json").read_text())
    st = summary["settings"]["24"]
    assert st["runs"] == 1 and st["n_poses"] == 24
    held = st["methods"]["mlp-structured"]["held_repeats_um"][0]
    assert f"{held:.1f}" in (tmp_path / "curve.md").read_text()
    assert png.is_file() and (tmp_path / "curve_coverage.png").is_file()
    assert "curve_summary.json" in capsys.readouterr().out
