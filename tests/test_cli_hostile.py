"""Issue 12, classes 3, 4, 6 and 11 through the CLI: an output never replaces an input or a
non-regular file, every path problem is one line naming the path (exit 2) with nothing left
behind, and usage errors name the option on one line."""

from __future__ import annotations

import errno
import hashlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

from fourrrr.cli import main

# its module fixtures are built once: the whole file runs on one pytest-xdist worker
pytestmark = pytest.mark.xdist_group("test_cli_hostile")

REPO = Path(__file__).resolve().parents[1]


def _state(folder: Path) -> dict[str, str]:
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_symlink():
            out[p.name] = "link->" + os.readlink(p)
        elif p.is_fifo():
            out[p.name] = "fifo"
        elif p.is_file():
            out[p.name] = hashlib.sha256(p.read_bytes()).hexdigest()
        elif p.is_dir():
            out[p.name] = "dir"
    return out


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """A folder with a measured campaign, a compensator, a targets file, a folder, a FIFO and a symlink."""
    d = tmp_path_factory.mktemp("lab")
    assert main(["measure", "--backend", "analytic", "--no-progress", "-o", str(d / "data.csv")]) == 0
    assert main(["calibrate", str(d / "data.csv"), "-o", str(d / "model.json")]) == 0
    (d / "targets.csv").write_text("x_mm,y_mm,phi_deg\n0,0,0\n10,10,0\n")
    (d / "folder").mkdir()
    os.mkfifo(d / "fifo")
    (d / "link.json").symlink_to(d / "targets.csv")
    return d


def _refused(lab: Path, capsys, argv: list[str], *needles: str) -> str:
    before = _state(lab)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in err, (needle, err)
    assert _state(lab) == before, "a refused command changed the folder"
    return err


def test_output_never_replaces_an_input(lab, capsys):
    d = str(lab)
    _refused(lab, capsys, ["calibrate", f"{d}/data.csv", "-o", f"{d}/data.csv"], "would overwrite the input")
    _refused(
        lab,
        capsys,
        ["compensate", "--model", f"{d}/model.json", "--targets", f"{d}/targets.csv", "-o", f"{d}/targets.csv"],
        "would overwrite the input",
    )
    _refused(
        lab,
        capsys,
        ["compensate", "--model", f"{d}/model.json", "--targets", f"{d}/targets.csv", "-o", f"{d}/model.json"],
        "would overwrite the input",
    )
    # the same file by another name is the same file
    _refused(lab, capsys, ["calibrate", f"{d}/data.csv", "-o", f"{d}/folder/../data.csv"], "would overwrite")


def test_output_must_be_a_regular_file(lab, capsys):
    d = str(lab)
    for target, kind in (
        (f"{d}/folder", "a folder"),
        (f"{d}/fifo", "a FIFO"),
        (f"{d}/link.json", "symbolic link"),
        ("/dev/full", "character device"),
        ("/dev/null", "character device"),
    ):
        _refused(lab, capsys, ["calibrate", f"{d}/data.csv", "-o", target], target, kind)
    _refused(lab, capsys, ["calibrate", f"{d}/data.csv", "-o", ""], "empty path")
    _refused(lab, capsys, ["calibrate", f"{d}/data.csv", "-o", f"{d}/data.csv/m.json"], "not a folder")
    _refused(lab, capsys, ["measure", "--backend", "analytic", "--no-progress", "-o", f"{d}/folder"], "a folder")


def test_input_must_be_a_readable_regular_file(lab, capsys):
    d = str(lab)
    _refused(lab, capsys, ["calibrate", f"{d}/folder", "-o", f"{d}/x.json"], f"{d}/folder", "a folder")
    _refused(lab, capsys, ["calibrate", f"{d}/fifo", "-o", f"{d}/x.json"], "a FIFO")  # would block if opened
    _refused(lab, capsys, ["calibrate", f"{d}/missing.csv", "-o", f"{d}/x.json"], "no such CSV file")
    _refused(
        lab,
        capsys,
        ["compensate", "--model", f"{d}/folder", "--targets", f"{d}/targets.csv", "-o", f"{d}/c.csv"],
        "a folder",
    )
    _refused(
        lab,
        capsys,
        ["compensate", "--model", f"{d}/model.json", "--targets", f"{d}/fifo", "-o", f"{d}/c.csv"],
        "a FIFO",
    )


def test_disk_full_is_one_line_and_leaves_nothing(lab, capsys, monkeypatch):
    from fourrrr.io import files as fileio

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(fileio.os, "fsync", full)
    _refused(
        lab,
        capsys,
        ["compensate", "--model", f"{lab}/model.json", "--targets", f"{lab}/targets.csv", "-o", f"{lab}/c.csv"],
        f"{lab}/c.csv",
        "no space left on the device",
    )


def test_unwritable_folder_is_one_line(lab, capsys):
    # /proc refuses new files even to root (a chmod'ed folder does not stop root)
    _refused(lab, capsys, ["calibrate", f"{lab}/data.csv", "-o", "/proc/fourrrr-test.json"], "/proc/fourrrr-test.json")


@pytest.mark.parametrize(
    "argv, option",
    [
        (["measure", "--seed", "-1", "-o", "x.csv"], "--seed"),
        (["measure", "--robot-seed", "x", "-o", "x.csv"], "--robot-seed"),
        (["repeatability", "--cycles", "1"], "--cycles"),
        (["evaluate", "--dense", "0"], "--dense"),
        (["sensitivity", "-o", "s", "--grid", "-4"], "--grid"),
    ],
)
def test_usage_errors_name_the_option_on_one_line(argv, option, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"argument {option}" in err, err


def _train(tmp_path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(REPO / "training" / "train_residual.py"), "--no-progress", *args],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_train_residual_path_problems_are_one_line(lab, tmp_path):
    for args, needle in (
        (["--measurements", f"{lab}/data.csv", "--out", f"{lab}/data.csv"], "must end in .json"),
        (["--measurements", f"{lab}/folder", "--out", str(tmp_path / "m.json")], "a folder"),
        (["--measurements", f"{lab}/data.csv", "--out", f"{lab}/folder"], "must end in .json"),
        (["--seed", "-1", "--out", str(tmp_path / "m.json")], "seed (--seed) is -1"),
    ):
        before = _state(lab)
        r = _train(tmp_path, *args)
        err = r.stderr.strip()
        assert r.returncode == 2 and len(err.splitlines()) == 1 and needle in err, (args, err)
        assert _state(lab) == before and not list(tmp_path.iterdir())


def test_only_our_errors_become_one_line(capsys):
    """A FourrrrError is the user's: one line, exit 2. Any other exception is a bug of ours and
    keeps its traceback (the old CLI turned every ValueError into a one-liner, hiding bugs)."""
    from fourrrr.cli import run_reporting_errors
    from fourrrr.errors import CSVFormatError, FourrrrError, InputError

    def fails(exc):
        raise exc

    for exc in (InputError("--x is -1"), CSVFormatError("bad", path="a.csv", row=3)):
        assert run_reporting_errors("prog", fails, exc) == 2
        assert capsys.readouterr().err == f"prog: error: {exc}\n"
        assert isinstance(exc, FourrrrError) and isinstance(exc, ValueError)
    for bug in (ValueError("a bug"), KeyError("k"), ImportError("x")):
        with pytest.raises(type(bug)):
            run_reporting_errors("prog", fails, bug)


@pytest.mark.parametrize(
    "option, value, needle",
    [
        ("--epochs", "-1", "epochs (--epochs) is -1"),
        ("--hidden", "0", "hidden (--hidden) is 0"),
        ("--ensemble", "0", "ensemble (--ensemble) is 0"),
        ("--harmonics", "0", "harmonics (--harmonics) is 0"),
        ("--lr", "nan", "argument --lr: 'nan' is not a number"),
        ("--lr", "9e39", "lr (--lr) is 9e+39"),
        ("--lr", "0", "lr (--lr) is 0.0"),
        ("--weight-decay", "-1", "weight_decay (--weight-decay) is -1.0"),
        ("--weight-decay", "inf", "argument --weight-decay: 'inf' is not a number"),
    ],
)
def test_a_training_option_out_of_range_is_refused_before_anything_is_written(tmp_path, capsys, option, value, needle):
    """Issue 28, class 5: --hidden 0 --no-select wrote the model before its refusal; --epochs -1 was
    accepted and recorded. Every value is checked where the settings are made, before any work."""
    from fourrrr.studies.train_residual import cli

    out = tmp_path / "o.json"
    with pytest.raises(SystemExit) as info:
        cli([option, value, "--no-select", "--out", str(out), "--no-progress"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err, err
    assert list(tmp_path.iterdir()) == []
