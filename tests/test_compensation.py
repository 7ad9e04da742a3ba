"""Compensators (SPEC §8): joint-space compensation, IDW (Eq. 13), files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from fourrrr.compensation import (
    Compensator,
    GeometricCompensator,
    IDWCompensator,
    ModelFileError,
    idw,
    load_compensator,
    read_model_envelope,
    read_model_file,
    recorded_robot,
)
from fourrrr.io import model_file
from fourrrr.io.files import PathError
from fourrrr.measure import CALIBRATION_PLAN, TEST_POINTS
from fourrrr.model import WorkspaceError, forward
from fourrrr.model.description import load_robot, paper_robot, parse_robot_toml, shipped_robot
from fourrrr.model.geometry import Geometry, random_errors

ARC = Geometry.nominal().orientation_arc_mm_per_rad  # IDW: phi counted at the platform radius [mm/rad]


def test_geometric_compensation_with_true_geometry_is_exact():
    g = Geometry.from_errors(random_errors(np.random.default_rng(0), np.radians(0.05), 0.05, 4))
    comp = GeometricCompensator(g)
    reached = forward(g, comp.command(TEST_POINTS))
    assert np.abs(reached - TEST_POINTS).max() < 1e-9


def test_idw_exact_at_measured_points_and_weighted_between():
    rng = np.random.default_rng(1)
    pts = CALIBRATION_PLAN
    vals = rng.normal(0, 0.1, (48, 3))
    assert np.array_equal(idw(pts, vals, pts, ARC), vals)
    q = np.array([[10.0, 10.0, 0.0]])  # midway between four grid poses
    out = idw(pts, vals, q, ARC)[0]
    d = np.linalg.norm(pts[:, :2] - q[0, :2], axis=1)
    z = d**-3.0 / np.sum(d**-3.0)
    assert np.allclose(out, z @ vals, rtol=0, atol=1e-15)
    assert np.all(out <= vals.max(axis=0)) and np.all(out >= vals.min(axis=0))  # a convex combination


def test_idw_compensator_predistorts_to_fixed_point():
    g = Geometry.nominal()
    pts = CALIBRATION_PLAN
    shift = np.array([0.05, -0.03, 1e-4])  # a constant residual: the robot lands `shift` off
    comp = IDWCompensator(GeometricCompensator(g), pts, np.tile(shift, (48, 1)))
    reached = forward(g, comp.command(TEST_POINTS)) + shift
    assert np.abs(reached - TEST_POINTS).max() < 1e-12


def test_shared_interface_and_round_trip(tmp_path):
    g = Geometry.from_errors(random_errors(np.random.default_rng(2), np.radians(0.05), 0.05, 4))
    geo = GeometricCompensator(g)
    both = IDWCompensator(geo, CALIBRATION_PLAN, np.random.default_rng(3).normal(0, 0.01, (48, 3)))
    for comp in (geo, both):
        assert isinstance(comp, Compensator)
        path = tmp_path / f"{comp.kind}.json"
        comp.save(path)
        back = load_compensator(path)
        assert back.kind == comp.kind
        assert np.array_equal(back.command(TEST_POINTS), comp.command(TEST_POINTS))
        assert comp.command(TEST_POINTS[0]).shape == (4,)


def test_corrupt_or_mismatched_files_are_refused(tmp_path):
    comp = GeometricCompensator(Geometry.nominal())
    path = tmp_path / "m.json"
    comp.save(path)
    doc = json.loads(path.read_text())

    (tmp_path / "trunc.json").write_text(path.read_text()[:100])
    with pytest.raises(ModelFileError, match="corrupt or not JSON"):
        load_compensator(tmp_path / "trunc.json")

    edited = json.loads(path.read_text())
    edited["payload"]["geometry"]["errors"][0] = 1e-3
    (tmp_path / "edited.json").write_text(json.dumps(edited))
    with pytest.raises(ModelFileError, match="checksum"):
        load_compensator(tmp_path / "edited.json")

    other = dict(doc, geometry_version=doc["geometry_version"] + 1)
    (tmp_path / "other.json").write_text(json.dumps(other))
    with pytest.raises(ModelFileError, match="geometry version"):
        load_compensator(tmp_path / "other.json")

    # the checksum covers the kind: relabelling is caught as an edit; a new kind with a
    # recomputed checksum is an unknown kind
    (tmp_path / "kind.json").write_text(json.dumps(dict(doc, kind="teleport")))
    with pytest.raises(ModelFileError, match="checksum"):
        load_compensator(tmp_path / "kind.json")
    relabelled = dict(doc, kind="teleport")
    relabelled["sha256"] = model_file._digest(relabelled)
    (tmp_path / "kind2.json").write_text(json.dumps(relabelled))
    with pytest.raises(ModelFileError, match="unknown compensator kind"):
        load_compensator(tmp_path / "kind2.json")

    (tmp_path / "alien.json").write_text(json.dumps({"hello": 1}))
    with pytest.raises(ModelFileError, match="not a fourrrr compensator"):
        load_compensator(tmp_path / "alien.json")
    with pytest.raises(ModelFileError, match="no such model file"):
        load_compensator(tmp_path / "missing.json")
    assert read_model_file(path)[0] == "geometric"


def test_save_is_atomic_and_keeps_old_file_on_failure(tmp_path, monkeypatch):
    path = tmp_path / "m.json"
    GeometricCompensator(Geometry.nominal()).save(path)
    before = path.read_bytes()
    import fourrrr.io.files as c

    def boom(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(c.os, "replace", boom)
    with pytest.raises(PathError, match="disk full"):
        GeometricCompensator(Geometry.from_errors(np.full(28, 1e-4))).save(path)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["m.json"]  # no temp file left


def test_unreachable_target_names_chain():
    with pytest.raises(WorkspaceError) as exc:
        GeometricCompensator(Geometry.nominal()).command([[0, 0, 0], [300, 0, 0]])
    assert exc.value.index == 1 and exc.value.chain in (1, 2, 3, 4)
    assert f"chain {exc.value.chain}" in str(exc.value)


# --- any robot, and the robot a model file records (issue 14) --------------------------------------

THREE = shipped_robot("3rrr-120")


def _three_models() -> tuple[GeometricCompensator, IDWCompensator]:
    g = Geometry.from_errors(random_errors(np.random.default_rng(4), np.radians(0.05), 0.05, THREE.n_chains), THREE)
    geo = GeometricCompensator(g)
    return geo, IDWCompensator(geo, CALIBRATION_PLAN, np.random.default_rng(5).normal(0, 0.01, (48, 3)))


def test_3rrr_models_command_save_load_and_record_their_robot(tmp_path):
    """A 3RRR's geometric and IDW models: three commands per target, exact after a save/load, and the
    file records the 3RRR (its text parses back to the same SHA-256)."""
    for comp in _three_models():
        reached = forward(
            comp.geometry,
            comp.base.command(TEST_POINTS) if isinstance(comp, IDWCompensator) else comp.command(TEST_POINTS),
        )
        assert np.abs(reached - TEST_POINTS).max() < 1e-9
        path = tmp_path / f"{comp.kind}.json"
        comp.save(path)
        back = load_compensator(path, robot=THREE)
        assert back.geometry.robot == THREE and back.command(TEST_POINTS).shape == (8, 3)
        assert np.array_equal(back.command(TEST_POINTS), comp.command(TEST_POINTS))
        record = read_model_envelope(path).robot
        assert record is not None and record.sha256 == THREE.sha256
        assert parse_robot_toml(record.text).sha256 == THREE.sha256 == recorded_robot(path).sha256
        assert load_compensator(path, robot=shipped_robot("3rrr-120")).geometry.robot == THREE
        # a robot's name or file is resolved at the edges (the CLI, the envs), never in the library
        with pytest.raises(TypeError, match=r"load_compensator .*robot must be a RobotDescription, got str '3rrr-120'"):
            load_compensator(path, robot="3rrr-120")  # type: ignore[arg-type]


def test_a_model_of_another_robot_is_refused_in_one_line(tmp_path):
    geo, both = _three_models()
    geo.save(tmp_path / "three.json")
    GeometricCompensator(Geometry.nominal()).save(tmp_path / "paper.json")
    asym = tmp_path / "asym.toml"
    asym.write_text(shipped_robot("4rrr-asym").to_toml())
    for path, wanted, found in (
        (tmp_path / "three.json", "paper-4rrr", "3rrr-120"),
        (tmp_path / "three.json", asym, "3rrr-120"),
        (tmp_path / "paper.json", "3rrr-120", "paper-4rrr"),
    ):
        with pytest.raises(ModelFileError) as exc:
            load_compensator(path, robot=load_robot(wanted))
        text = str(exc.value)
        assert "\n" not in text
        want = load_robot(wanted)
        assert f"model was calibrated for robot '{found}' (sha256 {load_robot(found).sha256[:16]}), " in text
        assert text.endswith(f"not '{want.name}' (sha256 {want.sha256[:16]})")


def test_an_old_format_file_reads_as_the_paper_robot(tmp_path):
    """A file of format 2 (before robot files: no robot recorded, geometry version 1) is the paper's robot."""
    errors = random_errors(np.random.default_rng(6), np.radians(0.05), 0.05, 4)
    v1 = {"version": 1, "L1_mm": 245.0, "L2_mm": 242.0, "L3_mm": 112.0, "L4_mm": 400.0, "errors": errors.tolist()}
    doc = {"format": model_file.FILE_FORMAT, "format_version": 2, "geometry_version": 1, "kind": "geometric"}
    doc["payload"] = {"geometry": v1, "mode": 1}
    doc["sha256"] = model_file._digest(doc, 2)
    path = tmp_path / "old.json"
    path.write_text(json.dumps(doc))
    assert read_model_envelope(path).robot is None and read_model_envelope(path).format_version == 2
    comp = load_compensator(path, robot=shipped_robot("paper-4rrr"))
    assert comp.geometry == Geometry.from_errors(errors) and comp.geometry.robot == paper_robot()
    assert recorded_robot(path) == paper_robot()
    with pytest.raises(ModelFileError, match="calibrated for robot 'paper-4rrr'.*not '3rrr-120'"):
        load_compensator(path, robot=THREE)
    # a format-2 file is read as the paper's robot: the checksum of format 3 would not match it
    relabelled = dict(doc, format_version=3)
    (tmp_path / "relabelled.json").write_text(json.dumps(relabelled))
    with pytest.raises(ModelFileError, match="checksum"):
        load_compensator(tmp_path / "relabelled.json")


def test_3rrr_unreachable_target_names_row_and_chain():
    """A target the model's robot cannot reach: one line naming the row and the chain, for both kinds."""
    for comp in _three_models():
        with pytest.raises(WorkspaceError) as exc:
            comp.command([[0, 0, 0], [10, 0, 0], [300, 0, 0]])
        text = str(exc.value)
        assert exc.value.index == 2 and exc.value.chain in (1, 2, 3)
        assert f"chain {exc.value.chain}" in text and "\n" not in text


def test_the_checksum_docs_file_formats_gives_is_the_one_files_carry(tmp_path, monkeypatch):
    """Issue 28, class 8: docs/file-formats.md described format 2's five fields, which today's files
    refuse. Its hand check, run as written, accepts a fresh file and refuses an edited one."""
    import re
    from pathlib import Path

    doc = (Path(__file__).resolve().parents[1] / "docs" / "file-formats.md").read_text()
    block = re.search(r"To check a file's checksum by hand.*?```python\n(.*?)```", doc, re.S)
    assert block is not None
    comp = GeometricCompensator(Geometry.nominal())
    comp.save(tmp_path / "model.json")
    monkeypatch.chdir(tmp_path)
    exec(block.group(1), {})  # noqa: S102 - the docs' own snippet, on our own file
    d = json.loads((tmp_path / "model.json").read_text())
    d["format_version"] = 3  # relabelled: the hand check (and the loader) must fail
    (tmp_path / "model.json").write_text(json.dumps(d))
    with pytest.raises(AssertionError):
        exec(block.group(1), {})  # noqa: S102
