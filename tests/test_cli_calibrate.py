"""`fourrrr calibrate` and `fourrrr compensate` on SPEC §10 files, good and malformed."""

from __future__ import annotations

import numpy as np
import pytest

from fourrrr.cli import main
from fourrrr.compensation import load_compensator
from fourrrr.measure import TEST_POINTS, read_commands_csv, write_csv, write_targets_csv

# its module fixtures are built once: the whole file runs on one pytest-xdist worker
pytestmark = pytest.mark.xdist_group("test_cli_calibrate")

HEADER = "x_mm,y_mm,phi_deg,alpha1_deg,alpha2_deg,alpha3_deg,alpha4_deg,m1x_mm,m1y_mm,m2x_mm,m2y_mm"


@pytest.fixture(scope="module")
def data_csv(tmp_path_factory, paper_campaign):
    path = tmp_path_factory.mktemp("cal") / "data.csv"
    write_csv(path, paper_campaign[2])
    return path


@pytest.mark.parametrize("method", ["paper", "geometric", "geometric+idw"])
def test_calibrate_then_compensate(tmp_path, data_csv, method, capsys):
    model = tmp_path / "model.json"
    assert main(["calibrate", str(data_csv), "--method", method, "-o", str(model)]) == 0
    out = capsys.readouterr().out
    assert "rank 20 of 28" in out and "unidentifiable combinations (8)" in out
    targets = tmp_path / "t.csv"
    write_targets_csv(targets, TEST_POINTS)
    cmds = tmp_path / "cmd.csv"
    assert main(["compensate", "--model", str(model), "--targets", str(targets), "-o", str(cmds)]) == 0
    t, a = read_commands_csv(cmds)
    assert np.array_equal(t, TEST_POINTS)
    assert np.allclose(a, load_compensator(model).command(TEST_POINTS), rtol=0, atol=1e-15)


def _lines(data_csv):
    return data_csv.read_text().splitlines()


@pytest.mark.parametrize(
    "mutate, expect",
    [
        (lambda ls: [ls[0].replace("m2y_mm", "")] + ls[1:], "column"),
        (lambda ls: ls[:3] + [ls[3].replace(ls[3].split(",")[1], "abc", 1)] + ls[4:], "row 3"),
        (lambda ls: ls[:5] + [",".join(["nan"] + ls[5].split(",")[1:])] + ls[6:], "row 5"),
        (lambda ls: ls[:8] + [ls[2]] + ls[8:], "duplicate"),
        (lambda ls: ls[:11], "fewer than the 20 identifiable"),
    ],
)
def test_malformed_input_is_refused_and_writes_nothing(tmp_path, data_csv, mutate, expect, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(mutate(_lines(data_csv))) + "\n")
    model = tmp_path / "model.json"
    assert main(["calibrate", str(bad), "-o", str(model)]) == 2
    err = capsys.readouterr().err
    assert expect in err, err
    assert not model.exists()


def test_compensate_unreachable_target_names_row_and_chain(tmp_path, data_csv, capsys):
    model = tmp_path / "m.json"
    assert main(["calibrate", str(data_csv), "--method", "geometric", "-o", str(model)]) == 0
    targets = tmp_path / "t.csv"
    targets.write_text("x_mm,y_mm,phi_deg\n30,0,0\n300,30,0\n")
    out = tmp_path / "cmd.csv"
    assert main(["compensate", "--model", str(model), "--targets", str(targets), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "row 2" in err and "chain" in err and not out.exists()


def test_compensate_refuses_a_corrupt_model(tmp_path, capsys):
    model = tmp_path / "m.json"
    model.write_text("{not json")
    targets = tmp_path / "t.csv"
    write_targets_csv(targets, TEST_POINTS)
    assert main(["compensate", "--model", str(model), "--targets", str(targets), "-o", str(tmp_path / "o.csv")]) == 2
    assert "corrupt" in capsys.readouterr().err


def _with_outlier(lines: list[str], row: int, column: str, mm: float) -> list[str]:
    """The CSV lines with ``mm`` added to one column of data row ``row`` (1-based)."""
    j = HEADER.split(",").index(column)
    cells = lines[row].split(",")
    cells[j] = repr(float(cells[j]) + mm)
    return lines[:row] + [",".join(cells)] + lines[row + 1 :]


@pytest.mark.parametrize("column, mm", [("m1x_mm", 10.0), ("m1x_mm", 1.0), ("m2x_mm", 1.0)])
def test_an_outlier_row_is_refused_and_writes_nothing(tmp_path, data_csv, column, mm, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(_with_outlier(_lines(data_csv), 17, column, mm)) + "\n")
    model = tmp_path / "model.json"
    assert main(["calibrate", str(bad), "-o", str(model)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith(f"fourrrr calibrate: error: {bad}: 1 measured pose of 48")
    assert "row 17 (x_mm=-20, y_mm=-20, phi_deg=0)" in err and "--drop-outliers" in err and "row 18" not in err
    point = "O1' (m1x_mm, m1y_mm)" if column.startswith("m1") else "O2' (m2x_mm, m2y_mm)"
    off = float(err.split(point)[1].split(" mm off")[0])
    assert abs(off - mm) < 0.2  # the named point is off by what was planted, to the robot's unmodelled error
    assert not model.exists()


def test_drop_outliers_drops_the_row_and_fits_the_other_47(tmp_path, data_csv, capsys):
    lines = _lines(data_csv)
    bad, clean = tmp_path / "bad.csv", tmp_path / "clean.csv"
    bad.write_text("\n".join(_with_outlier(lines, 17, "m1x_mm", 10.0)) + "\n")
    clean.write_text("\n".join(lines[:17] + lines[18:]) + "\n")
    m_bad, m_clean = tmp_path / "bad.json", tmp_path / "clean.json"
    assert main(["calibrate", str(bad), "--drop-outliers", "-o", str(m_bad)]) == 0
    out = capsys.readouterr().out
    assert "outliers dropped (1 of 48 rows, fit on the other 47" in out and "  row 17 (x_mm=-20" in out
    assert main(["calibrate", str(clean), "-o", str(m_clean)]) == 0
    assert "outliers dropped" not in capsys.readouterr().out
    assert np.array_equal(load_compensator(m_bad).command(TEST_POINTS), load_compensator(m_clean).command(TEST_POINTS))


@pytest.mark.parametrize("rows", [1, 19])
def test_too_few_poses_are_refused(tmp_path, data_csv, rows, capsys):
    bad = tmp_path / "few.csv"
    bad.write_text("\n".join(_lines(data_csv)[: rows + 1]) + "\n")
    model = tmp_path / "model.json"
    assert main(["calibrate", str(bad), "-o", str(model)]) == 2
    err = capsys.readouterr().err
    assert f"{bad}: {rows} pose" in err and "fewer than the 20 identifiable parameters" in err
    assert "at least 20 poses" in err and not model.exists()
