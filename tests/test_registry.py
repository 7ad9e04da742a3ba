"""One registry of compensators: a compensator defined here, outside the package, and registered
through the public API (``compensation.register_kind`` for its model-file kind,
``compensation.register_method`` for its method) shows up in ``fourrrr calibrate --method``,
``fourrrr compensate``, ``fourrrr evaluate``'s table and the report's study without any file of the
package knowing it; the package's own plug-in (the RL policy) comes in by its entry point; and the
study's cache keys hash every module its jobs run."""

from __future__ import annotations

import ast
import shutil
from pathlib import Path

import numpy as np
import numpy.typing as npt
import pytest

import fourrrr
from fourrrr import compensation
from fourrrr.compensation import registry
from fourrrr.compensation.registry import FitContext, Kind, Method
from fourrrr.model.description import RobotDescription, paper_robot
from fourrrr.model.geometry import Geometry
from fourrrr.model.kinematics import inverse

TOY = "nominal-offset"
TOY_LABEL = "toy: nominal + 5 µm"
TOY_OFFSET = np.array([0.005, 0.0, 0.0])  # the toy aims this far off the target [mm, mm, rad]
CSV_RAD = 1e-12  # a command's round trip through the CSV's degrees text (repr, then radians) [rad]
TOY_SCHEMA = {
    "type": "object",
    "required": ["offset_mm_mm_rad"],
    "additionalProperties": False,
    "properties": {"offset_mm_mm_rad": {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3}},
}


class NominalOffset:
    """Nominal inverse kinematics of the target shifted by a constant: the least a compensator is."""

    kind = TOY

    def __init__(self, robot: RobotDescription, offset: npt.ArrayLike = TOY_OFFSET) -> None:
        self.robot = robot
        self.offset = np.asarray(offset, dtype=np.float64)

    def command(self, target_poses: npt.ArrayLike) -> npt.NDArray[np.float64]:
        return inverse(Geometry.nominal(self.robot), np.asarray(target_poses, dtype=np.float64) + self.offset)

    def save(self, path) -> None:
        payload = {"offset_mm_mm_rad": self.offset.tolist()}
        compensation.write_model_file(path, TOY, payload, robot=compensation.robot_record(self.robot))


def _fit(ctx: FitContext) -> NominalOffset:
    return NominalOffset(ctx.description)


def _load(payload: dict, path: Path) -> NominalOffset:
    return NominalOffset(paper_robot(), payload["offset_mm_mm_rad"])


@pytest.fixture
def toy():
    """The toy registered as a third party would, and taken out again afterwards."""
    compensation.register_kind(TOY, Kind(_load, lambda: TOY_SCHEMA))
    compensation.register_method(
        TOY, Method(TOY_LABEL, "#000000", _fit, "toy offset", model_based=True, calibrated=True)
    )
    yield
    del registry.KINDS[TOY], registry.METHODS[TOY]


def test_a_taken_name_is_refused():
    from fourrrr.errors import InputError

    with pytest.raises(InputError, match="compensation method 'paper' is already registered"):
        compensation.register_method("paper", Method("again", "#000000"))


def test_the_rl_policy_comes_in_by_its_entry_point():
    """No module of the compensation layer names fourrrr.rl: its kind and method are the plug-in's."""
    import importlib.metadata

    from fourrrr.rl import plugin

    (ep,) = importlib.metadata.entry_points(group=registry.PLUGIN_GROUP, name="rl")
    assert ep.load() is plugin.register
    assert registry.METHODS[plugin.RL_METHOD].label == plugin.RL_LABEL and "rl-policy" in registry.KINDS
    src = Path(registry.__file__).parent
    assert not [p.name for p in src.rglob("*.py") if "fourrrr.rl" in p.read_text()]


def test_a_registered_method_calibrates_and_compensates_from_the_command_line(toy, tmp_path, capsys):
    from fourrrr.cli import main
    from fourrrr.measure import read_commands_csv

    with pytest.raises(SystemExit):
        main(["calibrate", "--help"])
    assert TOY in capsys.readouterr().out
    csv, model = tmp_path / "m.csv", tmp_path / "toy.json"
    assert main(["measure", "--backend", "analytic", "-o", str(csv)]) == 0
    assert main(["calibrate", str(csv), "--method", TOY, "-o", str(model)]) == 0
    assert f"wrote {TOY} compensator" in capsys.readouterr().out
    assert compensation.read_model_file(model)[0] == TOY
    targets = tmp_path / "t.csv"
    targets.write_text("x_mm,y_mm,phi_deg\n10,-5,0\n-20,30,1\n")
    assert main(["compensate", "--model", str(model), "--targets", str(targets), "-o", str(tmp_path / "c.csv")]) == 0
    _, got = read_commands_csv(tmp_path / "c.csv")
    want = NominalOffset(paper_robot()).command(np.array([[10.0, -5.0, 0.0], [-20.0, 30.0, np.radians(1.0)]]))
    np.testing.assert_allclose(got, want, rtol=0, atol=CSV_RAD)


def test_a_registered_method_is_in_evaluate_s_table(toy, capsys):
    from fourrrr.cli import main

    assert main(["evaluate", "--backend", "analytic", "--dense", "3"]) == 0
    out = capsys.readouterr().out
    held, dense = out.split("Dense 3x3 grid")
    for block in (held, dense):
        assert TOY_LABEL in block
        for m in registry.METHODS.values():
            if m.model_based:
                assert m.label in block


def test_a_registered_method_is_in_the_study_and_report(toy, tmp_path):
    pytest.importorskip("torch")
    from fourrrr.studies.config import StudyConfig
    from fourrrr.studies.report import write_report
    from fourrrr.studies.runner import run_study

    cfg = StudyConfig.quick_config(
        robots=1, backend="analytic", curve_budgets=(24,), map_grid=5, models_dir=str(tmp_path / "no-models")
    )
    study = run_study(cfg, tmp_path / "r", progress=False, log=lambda *a: None, in_process=True)
    assert TOY in study["methods"] and study["labels"][TOY] == TOY_LABEL
    feat = study["featured"]
    assert feat["held_out"]["stats"][TOY]["n"] == 8
    assert TOY in feat["maps"]["errors"] and TOY in study["learning_curve"]["rms_um"]
    assert study["paired_pos_rms"][TOY]["n"] == 1
    report = write_report(tmp_path / "r").read_text()
    assert report.count(TOY_LABEL) >= 4  # headline, Table V (held-out, 120 mm, 160 mm), learning curve


# --- the cache key covers every module the jobs run ----------------------------------------------

# where the package is imported from: src/ in the repository, site-packages from an sdist or wheel
SRC = Path(fourrrr.__file__).resolve().parents[1]


def _closure() -> set[str]:
    from fourrrr.studies.cache import JOB_MODULES, source_closure

    return {
        p.resolve().relative_to(SRC).as_posix() for p in source_closure(*JOB_MODULES) if p.resolve().is_relative_to(SRC)
    }


def test_job_closure_has_what_the_jobs_run_and_not_the_report():
    files = _closure()
    for need in (
        "fourrrr/studies/jobs.py",
        "fourrrr/studies/story.py",
        "fourrrr/model/kinematics.py",
        "fourrrr/compensation/registry.py",
        "fourrrr/compensation/idw.py",
        "fourrrr/io/model_file.py",
        "fourrrr/calibration/identification.py",
        "fourrrr/measure/campaign.py",
    ):
        assert need in files, need
    assert any(f.startswith("fourrrr/compensation/residual_mlp") for f in files)
    assert not any(f.startswith("fourrrr/cli/") for f in files)
    assert not any(
        f.startswith(("fourrrr/studies/report", "fourrrr/studies/figures", "fourrrr/studies/runner")) for f in files
    )
    # every fourrrr module jobs.py imports, at any depth of its functions, is in the closure
    tree = ast.parse((SRC / "fourrrr/studies/jobs.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("fourrrr"):
            for a in node.names:
                sub = SRC / (node.module.replace(".", "/") + f"/{a.name}.py")
                mod = SRC / (node.module.replace(".", "/") + ".py")
                pkg = SRC / (node.module.replace(".", "/") + "/__init__.py")
                path = next(p for p in (sub, mod, pkg) if p.exists())
                assert path.relative_to(SRC).as_posix() in files, (node.module, a.name)


def test_editing_a_dependency_changes_the_code_hash(tmp_path):
    from fourrrr.studies.cache import JOB_MODULES, hash_files, source_closure

    paths = source_closure(*JOB_MODULES)
    copies = []
    for p in paths:
        q = tmp_path / p.parent.name / p.name
        q.parent.mkdir(exist_ok=True)
        if not q.exists():
            shutil.copyfile(p, q)
        copies.append(q)
    assert hash_files(copies) == hash_files(paths)
    kin = next(q for q in copies if q.parent.name == "model" and q.name == "kinematics.py")
    kin.write_text(kin.read_text() + "\n# an edit\n")
    assert hash_files(copies) != hash_files(paths)
