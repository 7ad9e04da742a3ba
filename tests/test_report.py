"""``fourrrr report`` end to end in quick mode, in a subprocess writing into tmp_path: every figure
opens and is not blank, the Markdown's numbers are study.json's, an interrupted study resumes,
and the numbers are those ``training/train_residual.py`` prints for the same robot and seed."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")

from fourrrr.compensation.registry import BEFORE  # noqa: E402
from fourrrr.studies.report import FIGURES  # noqa: E402

# its module fixtures are built once: the whole file runs on one pytest-xdist worker
pytestmark = pytest.mark.xdist_group("test_report")

ROOT = Path(__file__).resolve().parents[1]
QUICK_TRAINING = [
    "--epochs",
    "60",
    "--ensemble",
    "2",
    "--hidden",
    "4",
    "--harmonics",
    "6",
]  # = StudyConfig.quick_config


def _report(out: Path, *extra: str) -> subprocess.CompletedProcess:
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "fourrrr.studies.report",
            "--quick",
            "--robots",
            "2",
            "--out",
            str(out),
            "--models-dir",
            str(out / "no-models"),
            "--no-progress",
            *extra,
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    return r


@pytest.fixture(scope="module")
def quick(tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    out = tmp_path_factory.mktemp("report")
    return out, _report(out)


def _cells(md: str, label: str) -> list[list[str]]:
    """The cells of every Markdown table row whose first cell is ``label``."""
    rows = []
    for line in md.splitlines():
        if line.startswith("| "):
            cells = [c.strip() for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]
            if cells and cells[0] == label:
                rows.append(cells)
    return rows


def test_every_figure_is_a_real_png(quick):
    from PIL import Image

    out, _ = quick
    for name in FIGURES:
        path = out / name
        assert path.exists(), name
        with Image.open(path) as im:
            w, h = im.size
            a = np.asarray(im.convert("L"), dtype=np.float64)
        assert w >= 400 and h >= 300, (name, w, h)
        assert w <= 1400 and path.stat().st_size < 400_000, (name, w, path.stat().st_size)  # readable on GitHub
        # not blank: a fair share of the pixels is not background, and there is contrast
        assert np.mean(a < 250) > 0.03 and a.std() > 20, (name, np.mean(a < 250), a.std())
        assert f"]({name})" in (out / "report.md").read_text()


def test_table_v_numbers_come_from_study_json(quick):
    out, _ = quick
    study = json.loads((out / "study.json").read_text())
    md = (out / "report.md").read_text()
    held = study["featured"]["held_out"]
    for m, s in held["stats"].items():
        label = study["labels"][m]
        rows = _cells(md, label)
        # headline table, 3 Table V blocks, then the learning curve (not for every method)
        assert len(rows) >= 4, (label, len(rows))
        tv = rows[1]
        assert tv[1] == f"{s['dx_min_mm']:.4f} ~ {s['dx_max_mm']:.4f}"
        assert tv[2] == f"{s['dy_min_mm']:.4f} ~ {s['dy_max_mm']:.4f}"
        assert tv[3] == f"{s['dphi_abs_max_deg']:.4f}"
        assert tv[4] == f"{s['pos_rms_mm'] * 1e3:.2f}"
        if m != BEFORE:
            red = held["reduction_pct"][m]
            assert tv[6] == f"{red['dx']:.1f} / {red['dy']:.1f} / {red['dphi']:.1f}"
        head = rows[0]
        summ = study["summary"]["pos_rms_mm"][m]
        assert head[1] == f"{summ['mean'] * 1e3:.1f} ± {summ['std'] * 1e3:.1f}"
    # the summary is the mean and sample std of the per-robot figures
    vals = [r["stats"]["mlp-structured"]["pos_rms_mm"] for r in study["robots"]]
    assert study["summary"]["pos_rms_mm"]["mlp-structured"]["mean"] == pytest.approx(np.mean(vals), rel=1e-12)
    assert study["summary"]["pos_rms_mm"]["mlp-structured"]["std"] == pytest.approx(np.std(vals, ddof=1), rel=1e-12)
    # Table III row of the featured robot and Table IV row of dalpha_1
    iso = study["featured"]["iso9283"]
    assert _cells(md, iso["names"][0])[0][1] == f"{iso['l_bar_mm'][0]:.4f} ± {iso['three_s_mm'][0]:.4f}"
    ident = study["featured"]["identification"]["ours"]
    row = _cells(md, "dalpha_1 (mrad)")[0]
    assert row[3] == f"{ident['errors'][0] * 1e3:.2f} ± {ident['std'][0] * 1e3:.2f}"
    assert row[1] == f"{study['featured']['true_errors'][0] * 1e3:.2f}"


def test_numbers_agree_with_train_residual(quick, tmp_path):
    """The featured robot's Table V is what ``train_residual.py`` prints with the same settings."""
    out, _ = quick
    study = json.loads((out / "study.json").read_text())
    r = subprocess.run(
        [
            sys.executable,
            str(ROOT / "training" / "train_residual.py"),
            *QUICK_TRAINING,
            "--out",
            str(tmp_path / "m.json"),
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    printed = {}
    for line in r.stdout.split("Same, as the laser tracker")[0].splitlines():
        m = re.match(
            r"^(.+?)\s{2,}(-?\d+\.\d+) ~ (-?\d+\.\d+)\s+(-?\d+\.\d+) ~ (-?\d+\.\d+)\s+(\d+\.\d+)\s+(\d+\.\d+)", line
        )
        if m and not m.group(1).startswith("paper:"):
            printed[m.group(1).strip()] = m.groups()[1:]
    from fourrrr.compensation.registry import METHODS

    assert len(printed) == 6
    for key, s in study["featured"]["held_out"]["stats"].items():
        # the same digits, column by column (the worker processes run one BLAS thread, the script
        # as many as the machine has: the fits must not depend on that)
        want = tuple(
            f"{s[f]:.4f}"
            for f in ("dx_min_mm", "dx_max_mm", "dy_min_mm", "dy_max_mm", "dphi_abs_max_deg", "pos_rms_mm")
        )
        assert printed[METHODS[key].table_label] == want, key


def test_interrupted_study_resumes_from_cache(quick, tmp_path):
    out, _ = quick
    study = json.loads((out / "study.json").read_text())
    r = _report(out)
    assert "0 to run" in r.stdout
    again = json.loads((out / "study.json").read_text())
    assert again["timing"]["jobs_run"] == 0
    assert again["summary"] == study["summary"] and again["featured"]["held_out"] == study["featured"]["held_out"]
    # an interruption: one robot's result never written (and one half-written file)
    cached = sorted((out / "cache").glob("robot-1-*.json"))
    assert len(cached) == 1
    cached[0].unlink()
    maps = next((out / "cache").glob("maps-featured-*.json"))
    maps.write_text(maps.read_text()[:100])
    r = _report(out)
    assert "2 to run" in r.stdout, r.stdout
    # the half-written entry is named on one stderr line; the missing one is simply computed
    warned = [ln for ln in r.stderr.splitlines() if ln.startswith("cache entry ")]
    assert len(warned) == 1 and str(maps) in warned[0] and "not JSON" in warned[0], r.stderr
    resumed = json.loads((out / "study.json").read_text())
    assert resumed["timing"]["jobs_run"] == 2
    assert resumed["summary"] == study["summary"]  # deterministic: the redone robot gives the same numbers


def test_cli_entry_point_and_bad_arguments(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "fourrrr.cli", "report", "--help"], capture_output=True, text=True, cwd=ROOT, timeout=60
    )
    assert r.returncode == 0 and "--robots" in r.stdout and "--out" in r.stdout
    r = subprocess.run(
        [sys.executable, "-m", "fourrrr.cli", "report", "--robots", "0", "--out", str(tmp_path / "x")],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=60,
    )
    assert r.returncode == 2 and "--robots" in r.stderr
    assert not (tmp_path / "x").exists()


def test_a_report_on_the_3rrr(tmp_path):
    """``--robot 3rrr-120``: the study runs on that robot (21 parameters, its own P1..P8, its rank) and
    the report names it; every method of Table V is evaluated and the structured MLP beats the paper's."""
    from fourrrr.measure import test_points
    from fourrrr.model.description import shipped_robot

    out = tmp_path / "r3"
    _report(out, "--robot", "3rrr-120")
    study = json.loads((out / "study.json").read_text())
    md = (out / "report.md").read_text()
    three = shipped_robot("3rrr-120")
    assert study["robot"] == three.to_dict()
    assert len(study["param_names"]) == 21 and study["param_names"][-1] == "dL2_3"
    assert np.array_equal(np.asarray(study["test_points"]), test_points(three))
    assert study["featured"]["identification"]["ours"]["rank"] == 15  # 5n at phi = 0
    assert md.startswith("# 3rrr-120 (3 chains) calibration report")
    assert "--robot 3rrr-120" in md
    stats = study["featured"]["held_out"]["stats"]
    for m, s in stats.items():
        if s.get("n"):
            assert len(_cells(md, study["labels"][m])) >= 4, m
    assert stats["mlp-structured"]["pos_max_mm"] < stats["paper"]["pos_max_mm"]


def test_the_rl_dots_of_the_study_figure_are_in_micrometres_like_every_other_row():
    """reports/paper/study_rms.png drew the RL row's per-robot dots at 1e-3..1e-2 (mm read as µm)
    beside its 5.2 µm bar."""
    from fourrrr.rl.plugin import RL_METHOD
    from fourrrr.studies.figures import robot_pos_rms_um

    robot = {"stats": {"ours-mlp-structured": {"pos_rms_mm": 0.0056}}, "rl_stats": {"pos_rms_mm": 0.0052}}
    assert robot_pos_rms_um(robot, "ours-mlp-structured") == pytest.approx(5.6)
    assert robot_pos_rms_um(robot, RL_METHOD) == pytest.approx(5.2)
    assert robot_pos_rms_um({"stats": {}, "rl_stats": None}, RL_METHOD) is None


def test_reproduce_lines_name_a_preset_other_than_the_default():
    """A report's reproduce line ran the default preset whatever the study's was: the committed
    paper-no-backlash report's said `train_residual.py --out ...`, which trains the paper preset."""
    import json
    from pathlib import Path

    from fourrrr.studies.report_sections import _repro

    study = json.loads(
        (Path(__file__).resolve().parents[1] / "reports" / "paper-no-backlash" / "study.json").read_text()
    )
    assert study["config"]["preset"] == "paper-no-backlash"
    assert "--preset paper-no-backlash --robot-seed 3 --seed 3 " in _repro(study, 3, 3)
    study["config"]["preset"] = "paper"
    assert "--preset" not in _repro(study, None, 0)
