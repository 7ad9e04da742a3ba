"""``fourrrr report --instrument``: the whole study read by a lab's instrument in simulated setups (SPEC
§12), every error the tool point's in its frame, and the same numbers as the command the report names."""

from __future__ import annotations

import json
import re
import shlex

import pytest
from hypothesis import given
from hypothesis import strategies as st

from fourrrr.cli import main
from fourrrr.io.files import MAX_PATH_NAME_CHARS, name_for_path

# its module fixture is built once: the whole file runs on one pytest-xdist worker
pytestmark = pytest.mark.xdist_group("test_report_instrument")


@pytest.fixture(scope="module")
def lab_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("lab-report") / "r"
    args = ["report", "--quick", "--robots", "1", "--backend", "analytic", "--no-progress", "--workers", "2"]
    assert main([*args, "--instrument", "tracker-2smr", "--setup-seed", "3", "--out", str(out)]) == 0
    return out


def test_a_labs_report_names_its_instrument_and_scores_in_its_frame(lab_report):
    study = json.loads((lab_report / "study.json").read_text())
    cfg = study["config"]
    assert cfg["instrument"] == "tracker-2smr" and cfg["setup_seed"] == 3 and len(cfg["instrument_sha256"]) == 64
    md = (lab_report / "report.md").read_text()
    assert "**Instrument**: every campaign is read by instrument `tracker-2smr`" in md
    stats = study["featured"]["held_out"]["stats"]
    # the calibrated robot's tool point in the instrument's frame: µm, not the metres between the frames
    assert stats["mlp-structured"]["pos_rms_mm"] < stats["paper"]["pos_rms_mm"] < 0.1
    assert stats["before"]["pos_rms_mm"] < 1.0


def test_a_labs_report_gives_the_numbers_its_reproduction_command_prints(lab_report, capsys, tmp_path):
    """The featured robot's line names `train_residual.py --instrument ... --setup-seed ...`: run as named,
    it prints the same held-out RMS of every method (the same setup, campaign, registration and fits)."""
    from fourrrr.studies.train_residual import cli

    md = (lab_report / "report.md").read_text()
    cmd = re.search(r"Same numbers as `python training/train_residual\.py ([^`]*)` prints", md)
    assert cmd is not None, md[:2000]
    argv = shlex.split(cmd.group(1))
    argv[argv.index("--out") + 1] = str(tmp_path / "m.json")
    capsys.readouterr()
    assert cli([*argv, "--backend", "analytic", "--no-progress"]) == 0
    printed = capsys.readouterr().out
    from fourrrr.compensation.registry import METHODS

    study = json.loads((lab_report / "study.json").read_text())
    true_table = printed.split("Same, as instrument")[0]
    checked = 0
    for method, s in study["featured"]["held_out"]["stats"].items():
        row = next(ln for ln in true_table.splitlines() if ln.startswith(METHODS[method].table_label + " "))
        assert f"{s['pos_rms_mm']:.4f}" in row.split(), (method, row, s["pos_rms_mm"])
        checked += 1
    assert checked == 6


def test_rl_in_a_labs_report_is_refused_naming_the_way(tmp_path, capsys):
    out = tmp_path / "never"
    assert main(["report", "--quick", "--rl", "--instrument", "tracker-1smr", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "train_rl.py --base MODEL --instrument FILE" in err
    assert not out.exists()


@given(st.text(max_size=200))
def test_a_name_from_a_file_is_one_safe_path_component(text):
    name = name_for_path(text)
    assert name and "/" not in name and "\\" not in name and not name.startswith(".")
    assert len(name) <= MAX_PATH_NAME_CHARS and name.isascii()
    assert name_for_path(name) == name  # what it keeps, it keeps
