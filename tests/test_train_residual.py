"""training/train_residual.py end to end, tiny, in subprocesses writing into tmp_path."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("torch")
pytest.importorskip("tyro")

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "training" / "train_residual.py"
TINY = ["--backend", "analytic", "--epochs", "60", "--ensemble", "2", "--hidden", "4", "--harmonics", "6",
        "--no-progress"]


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=120)


def test_story_then_csv_and_same_bytes(tmp_path):
    out1, out2 = tmp_path / "a.json", tmp_path / "b.json"
    r = _run(*TINY, "--out", str(out1))
    assert r.returncode == 0, r.stderr
    assert "MLP structured" in r.stdout and "paper (lin.+IDW)" in r.stdout
    assert out1.exists() and out1.with_suffix(".pt").exists()
    r = _run(*TINY, "--out", str(out2))
    assert r.returncode == 0, r.stderr
    h = lambda p: hashlib.sha256(p.read_bytes()).hexdigest()  # noqa: E731
    assert h(out1.with_suffix(".pt")) == h(out2.with_suffix(".pt"))

    csv = tmp_path / "lab.csv"
    subprocess.run([sys.executable, "-m", "fourrrr.cli", "measure", "-o", str(csv), "--backend", "analytic",
                    "--no-progress"], check=True, cwd=ROOT, capture_output=True)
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
