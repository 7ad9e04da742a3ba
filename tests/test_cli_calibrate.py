"""`fourrrr calibrate` and `fourrrr compensate` on SPEC §10 files, good and malformed."""

from __future__ import annotations

import numpy as np
import pytest

from fourrrr.cli import main
from fourrrr.compensation import load
from fourrrr.measurement import TEST_POINTS, read_commands_csv, write_csv, write_targets_csv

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
    assert np.allclose(a, load(model).command(TEST_POINTS), rtol=0, atol=1e-15)


def _lines(data_csv):
    return data_csv.read_text().splitlines()


@pytest.mark.parametrize("mutate, expect", [
    (lambda ls: [ls[0].replace("m2y_mm", "")] + ls[1:], "column"),
    (lambda ls: ls[:3] + [ls[3].replace(ls[3].split(",")[1], "abc", 1)] + ls[4:], "row 3"),
    (lambda ls: ls[:5] + [",".join(["nan"] + ls[5].split(",")[1:])] + ls[6:], "row 5"),
    (lambda ls: ls[:8] + [ls[2]] + ls[8:], "duplicate"),
    (lambda ls: ls[:11], "fewer than the 20 identifiable"),
])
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
