"""Hostile input (issue 12): arbitrary bytes, arbitrary JSON and crafted files never give a
traceback, never write a file and never run code; every refusal is one of our one-line errors."""

from __future__ import annotations

import io
import json
import os
import pickle
import string
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fourrrr.compensation as compensation
from fourrrr.compensation import GeometricCompensator, IDWCompensator, ModelFileError
from fourrrr.compensation.framed import instrument_record
from fourrrr.io import model_file
from fourrrr.io.files import PathError
from fourrrr.io.shipped import shipped_model
from fourrrr.measure import (
    CSVFormatError,
    Measurements,
    read_commands_csv,
    read_csv,
    read_targets_csv,
    write_csv,
)
from fourrrr.model.description import paper_robot, shipped_robot
from fourrrr.model.geometry import Geometry

# its module fixtures are built once: the whole file runs on one pytest-xdist worker
pytestmark = pytest.mark.xdist_group("test_hostile_input")

READERS = (read_csv, read_targets_csv, read_commands_csv)
FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
MLP = shipped_model("residual_mlp.json")  # the shipped model (the repository's models/ links there)


def _files(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}


def _one_line(exc: BaseException) -> None:
    text = str(exc)
    assert text and "\n" not in text and "Traceback" not in text, text
    assert "np.float64(" not in text and "weights_only" not in text, text


@pytest.fixture(scope="module")
def good_csv(tmp_path_factory) -> bytes:
    """A plausible 12-pose campaign of the nominal robot, as CSV bytes."""
    from fourrrr.measure import LaserTracker, grid_plan
    from fourrrr.model.kinematics import inverse

    t = grid_plan(7, 60.0)[:12]
    m1, m2 = LaserTracker(seed=0).measure(t)
    path = tmp_path_factory.mktemp("csv") / "good.csv"
    write_csv(path, Measurements(t, inverse(Geometry.nominal(), t), m1, m2))
    return path.read_bytes()


@FUZZ
@given(data=st.binary(max_size=400))
def test_csv_readers_on_arbitrary_bytes(tmp_path, data):
    path = tmp_path / "in.csv"
    path.write_bytes(data)
    for reader in READERS:
        try:
            reader(path)
        except CSVFormatError as exc:
            _one_line(exc)
    assert _files(tmp_path) == {"in.csv": data}


@FUZZ
@given(data=st.data())
def test_csv_readers_on_mutated_rows(tmp_path, good_csv, data):
    """One cell of a good file replaced by arbitrary text, or a row cut or doubled."""
    lines = good_csv.decode().splitlines()
    row = data.draw(st.integers(1, len(lines) - 1))
    cells = lines[row].split(",")
    how = data.draw(st.sampled_from(["cell", "cut", "double", "number"]))
    if how == "cell":
        cells[data.draw(st.integers(0, len(cells) - 1))] = data.draw(
            st.text(alphabet=string.printable + "µ−×\u00a0\ufeff", max_size=12)
        )
    elif how == "number":
        cells[data.draw(st.integers(0, len(cells) - 1))] = repr(
            data.draw(st.floats(allow_nan=True, allow_infinity=True))
        )
    elif how == "cut":
        cells = cells[: data.draw(st.integers(1, len(cells) - 1))]  # (a blank line is skipped, by design)
    else:
        cells = cells + cells
    lines[row] = ",".join(cells)
    path = tmp_path / "in.csv"
    path.write_text("\n".join(lines) + "\n")
    before = _files(tmp_path)
    try:
        m = read_csv(path)
    except CSVFormatError as exc:
        _one_line(exc)
        assert f"row {row}" in str(exc) or "header" in str(exc) or "line" in str(exc)
    else:
        assert np.all(np.isfinite(m.targets)) and len(m) == len(lines) - 1
    assert _files(tmp_path) == before


JSON = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=20,
)


PAPER_RECORD = compensation.robot_record(paper_robot()).to_dict()


def _envelope(kind: str, payload, robot: dict | None = None) -> dict:
    """A well-formed envelope (checksum computed) around ``payload``, recording ``robot`` (default the paper's)."""
    doc = {
        "format": model_file.FILE_FORMAT,
        "format_version": model_file.FILE_FORMAT_VERSION,
        "geometry_version": 1,
        "kind": kind,
        "robot": PAPER_RECORD if robot is None else robot,
        "instrument": instrument_record().to_dict(),
        "payload": payload,
    }
    doc["sha256"] = model_file._digest(doc)
    return doc


def _load_quietly(path: Path):
    try:
        return compensation.load_compensator(path)
    except ModelFileError as exc:
        _one_line(exc)
        return None


@FUZZ
@given(data=st.binary(max_size=300))
def test_model_loader_on_arbitrary_bytes(tmp_path, data):
    path = tmp_path / "m.json"
    path.write_bytes(data)
    assert _load_quietly(path) is None
    assert _files(tmp_path) == {"m.json": data}


@FUZZ
@given(kind=st.sampled_from(sorted(compensation.KINDS) + ["teleport"]), payload=JSON)
def test_model_loader_on_arbitrary_json_with_valid_checksum(tmp_path, kind, payload):
    """A well-formed envelope (checksum recomputed) around any JSON payload is refused by the schema."""
    path = tmp_path / "m.json"
    path.write_text(json.dumps(_envelope(kind, payload)))
    before = _files(tmp_path)
    assert _load_quietly(path) is None
    assert _files(tmp_path) == before


def _paths(obj, prefix=()):
    """Every (path, value) inside a JSON document."""
    yield prefix, obj
    items = obj.items() if isinstance(obj, dict) else enumerate(obj) if isinstance(obj, list) else ()
    for k, v in items:
        yield from _paths(v, (*prefix, k))


def _payloads(tmp_path_factory) -> dict[str, tuple[Path, dict]]:
    folder = tmp_path_factory.mktemp("models")
    geo = Geometry.from_errors(np.full(28, 1e-4))
    GeometricCompensator(geo).save(folder / "geo.json")
    IDWCompensator(GeometricCompensator(geo), [[0, 0, 0], [10, 0, 0]], [[1e-3, 0, 0], [0, 1e-3, 0]]).save(
        folder / "idw.json"
    )
    out = {name: folder / f"{name}.json" for name in ("geo", "idw")}
    if MLP.exists():
        import shutil

        shutil.copy(MLP, folder / "mlp.json")
        for f in compensation.model_files(MLP)[1:]:
            shutil.copy(f, folder / f.name)
        out["mlp"] = folder / "mlp.json"
    return {k: (p, json.loads(p.read_text())) for k, p in out.items()}


@pytest.fixture(scope="module")
def saved_models(tmp_path_factory):
    return _payloads(tmp_path_factory)


@FUZZ
@given(data=st.data())
def test_model_loader_on_one_field_replaced(saved_models, data):
    """A real model with any one field replaced by arbitrary JSON, checksum recomputed: refused
    with one line, or loaded into a compensator that commands P1..P8 or refuses them in one line."""
    from fourrrr.measure import TEST_POINTS
    from fourrrr.model.kinematics import WorkspaceError

    name = data.draw(st.sampled_from(sorted(saved_models)))
    path, doc = saved_models[name]
    places = [p for p, _ in _paths(doc["payload"]) if p]
    where = data.draw(st.sampled_from(places))
    payload = json.loads(json.dumps(doc["payload"]))
    node = payload
    for k in where[:-1]:
        node = node[k]
    node[where[-1]] = data.draw(JSON)
    crafted = path.with_name(f"crafted-{name}.json")
    crafted.write_text(json.dumps(_envelope(doc["kind"], payload)))
    before = _files(path.parent)
    comp = _load_quietly(crafted)
    if comp is not None:
        try:
            cmd = comp.command(TEST_POINTS)
            assert cmd.shape == (8, 4) and np.all(np.isfinite(cmd))
        except (WorkspaceError, ValueError) as exc:
            _one_line(exc)
    assert _files(path.parent) == before


class _CreatesFile:
    """A pickle that, when unpickled, creates the file ``target``."""

    def __init__(self, target: Path):
        self.target = target

    def __reduce__(self):
        return (Path.touch, (self.target,))


@pytest.mark.skipif(not MLP.exists(), reason="needs the shipped residual model")
def test_residual_weights_that_are_a_pickle_never_run(tmp_path, saved_models):
    """Weights replaced by a pickle that would create a file, with every hash recomputed: refused in
    one line of ours (not torch's advice), and the file is never created."""
    import hashlib

    import torch

    path, doc = saved_models["mlp"]
    pwned = tmp_path / "pwned"
    buf = io.BytesIO()
    torch.save({"w1": _CreatesFile(pwned)}, buf, pickle_protocol=pickle.HIGHEST_PROTOCOL)
    evil = tmp_path / "m-0000000000000000.pt"
    evil.write_bytes(buf.getvalue())
    payload = dict(doc["payload"], weights_file=evil.name, weights_sha256=hashlib.sha256(buf.getvalue()).hexdigest())
    model = tmp_path / "m.json"
    model.write_text(json.dumps(_envelope("residual-mlp", payload)))
    with pytest.raises(ModelFileError, match="not a plain tensor file") as exc:
        compensation.load_compensator(model)
    _one_line(exc.value)
    assert not pwned.exists()


@pytest.mark.skipif(not MLP.exists(), reason="needs the shipped residual model")
def test_replacing_a_model_keeps_a_whole_model_at_every_step(tmp_path, monkeypatch):
    """A residual model (JSON + weights) replaced by another: a failure at either rename leaves the old
    one loadable and unchanged; after the switch the new one loads, and the old weights file is gone."""
    from fourrrr.compensation import residual_mlp as learned
    from fourrrr.io import files as fileio
    from fourrrr.measure import TEST_POINTS

    old = compensation.load_compensator(MLP)
    new = learned.LearnedCompensator(
        old.geometry,
        old.variant,
        {k: v * 1.01 for k, v in old.params.items()},
        old.features,
        old.meta,
        old.mode,
        old.domain,
    )
    path = tmp_path / "m.json"
    old.save(path)
    expect_old = compensation.load_compensator(path).command(TEST_POINTS)
    real_replace = os.replace
    for fail_at in (1, 2):  # 1: the new weights' rename, 2: the JSON's rename
        calls = {"n": 0}

        def flaky(src, dst, _fail_at=fail_at, calls=calls):
            calls["n"] += 1
            if calls["n"] == _fail_at:
                raise OSError(28, "No space left on device")
            return real_replace(src, dst)

        monkeypatch.setattr(fileio.os, "replace", flaky)
        with pytest.raises(PathError, match="no space left on the device"):
            new.save(path)
        monkeypatch.setattr(fileio.os, "replace", real_replace)
        assert np.array_equal(compensation.load_compensator(path).command(TEST_POINTS), expect_old)
        assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    weights = new.save(path)
    assert np.array_equal(compensation.load_compensator(path).command(TEST_POINTS), new.command(TEST_POINTS))
    assert not np.array_equal(new.command(TEST_POINTS), expect_old)
    # the new weights and at most a stale file of the failed try 2 (same content address as the new)
    assert {p.name for p in tmp_path.iterdir()} == {"m.json", weights.name}


def _crafted(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.skipif(not MLP.exists(), reason="needs the shipped residual model")
def test_integrity_covers_the_kind(tmp_path):
    """An MLP model relabelled 'geometric' (its payload untouched) was used as a geometric model,
    commands off by 0.24°: the checksum now covers the kind."""
    doc = json.loads(MLP.read_text())
    doc["kind"] = "geometric"
    with pytest.raises(ModelFileError, match="checksum mismatch") as exc:
        compensation.load_compensator(_crafted(tmp_path, "relabelled.json", json.dumps(doc)))
    _one_line(exc.value)


@pytest.mark.parametrize(
    "name, text, needle",
    [
        ("deep.json", "[" * 100_000 + "]" * 100_000, "nested too deeply"),
        (
            "nan.json",
            json.dumps(_envelope("geometric", {"geometry": Geometry.nominal().to_dict(), "mode": 1})).replace(
                '"mode": 1', '"mode": NaN'
            ),
            "NaN is not a number JSON allows",
        ),
        (
            "huge.json",
            json.dumps(_envelope("geometric", {"geometry": Geometry.nominal().to_dict(), "mode": 1})).replace(
                '"L1_mm": 245.0', '"L1_mm": 1e999'
            ),
            "overflows",
        ),
        (
            "iterations.json",
            json.dumps(
                _envelope(
                    "geometric+idw",
                    {
                        "base": {"geometry": Geometry.nominal().to_dict(), "mode": 1},
                        "points": [[0, 0, 0]],
                        "residuals": [[0, 0, 0]],
                        "power": 3.0,
                        "iterations": 10**9,
                    },
                )
            ),
            "field iterations",
        ),  # would hang
        (
            "type.json",
            json.dumps(
                _envelope("geometric", {"geometry": dict(Geometry.nominal().to_dict(), errors="abc"), "mode": 1})
            ),
            "field geometry.errors",
        ),
        (
            "mode.json",
            json.dumps(_envelope("geometric", {"geometry": Geometry.nominal().to_dict(), "mode": "1"})),
            "field mode",
        ),
    ],
)
def test_crafted_json_is_refused_by_the_schema(tmp_path, name, text, needle):
    """Crafted JSON with a valid checksum: deep nesting, non-finite numbers, a loop count that would
    hang, wrong types. Each one line naming the field; nothing runs."""
    with pytest.raises(ModelFileError, match=needle) as exc:
        compensation.load_compensator(_crafted(tmp_path, name, text))
    _one_line(exc.value)


def test_rewriting_a_model_keeps_the_sidecars_it_still_names(tmp_path):
    """Re-saving a payload that keeps its weights file (without passing the bytes again) must not
    delete that file."""
    path = tmp_path / "m.json"
    payload = {"geometry": Geometry.nominal().to_dict(), "mode": 1}
    compensation.write_model_file(path, "geometric", payload, sidecars={"notes_file": (".bin", b"n")})
    first = json.loads(path.read_text())["payload"]
    compensation.write_model_file(path, "geometric", first)
    assert (tmp_path / first["notes_file"]).read_bytes() == b"n"


# --- the robot a model file records (issue 14) ----------------------------------------------------


def _geometric_doc(robot_name: str = "paper-4rrr") -> dict:
    payload = {"geometry": Geometry.nominal(shipped_robot(robot_name)).to_dict(), "mode": 1}
    return _envelope("geometric", payload, compensation.robot_record(shipped_robot(robot_name)).to_dict())


def test_an_edited_recorded_robot_fails_the_checksum(tmp_path):
    """The envelope's SHA-256 covers the recorded robot: one link length changed in its text is an edit."""
    doc = _geometric_doc("3rrr-120")
    assert compensation.load_compensator(
        _crafted(tmp_path, "ok.json", json.dumps(doc))
    ).geometry.robot == shipped_robot("3rrr-120")
    doc["robot"]["toml"] = doc["robot"]["toml"].replace("L1_mm = 245.0", "L1_mm = 246.0", 1)
    assert "246.0" in doc["robot"]["toml"]
    with pytest.raises(ModelFileError, match="checksum mismatch") as exc:
        compensation.load_compensator(_crafted(tmp_path, "edited.json", json.dumps(doc)))
    _one_line(exc.value)


@pytest.mark.parametrize(
    "toml, needle",
    [
        ("name = 'x'\n[[chains]\n", "not a valid robot file .*not valid TOML"),  # not TOML
        ("name = 'x'\n", "not a valid robot file .*missing key 'chains'"),  # TOML, not a robot
        ("\n".join(shipped_robot("3rrr-120").to_toml().split("\n")[:-10]) + "\n", "not a valid robot file"),
    ],
)
def test_a_recorded_robot_that_does_not_parse_is_refused_in_one_line(tmp_path, toml, needle):
    """A crafted file (checksum recomputed) whose recorded robot text is no robot file."""
    doc = _envelope(
        "geometric", {"geometry": Geometry.nominal().to_dict(), "mode": 1}, {"sha256": "0" * 64, "toml": toml}
    )
    with pytest.raises(ModelFileError, match=needle) as exc:
        compensation.load_compensator(_crafted(tmp_path, "bad-robot.json", json.dumps(doc)))
    _one_line(exc.value)


def test_a_recorded_robot_must_be_its_sha_and_its_geometry_s_robot(tmp_path):
    """Checksum recomputed: a text of another robot than the recorded SHA-256, or a record of another
    robot than the payload's geometry, are refused in one line each."""
    doc = _geometric_doc("paper-4rrr")
    doc = _envelope(doc["kind"], doc["payload"], dict(doc["robot"], sha256=shipped_robot("3rrr-120").sha256))
    with pytest.raises(ModelFileError, match="not the recorded sha256") as exc:
        compensation.load_compensator(_crafted(tmp_path, "sha.json", json.dumps(doc)))
    _one_line(exc.value)
    doc = _envelope(doc["kind"], doc["payload"], compensation.robot_record(shipped_robot("3rrr-120")).to_dict())
    with pytest.raises(ModelFileError, match="records robot '3rrr-120'.*geometry is of robot 'paper-4rrr'") as exc:
        compensation.load_compensator(_crafted(tmp_path, "mixed.json", json.dumps(doc)))
    _one_line(exc.value)


@pytest.mark.parametrize("record", [None, "text", {"sha256": "0" * 64}, {"sha256": "xyz", "toml": "a"}])
def test_a_malformed_robot_record_is_refused_by_its_schema(tmp_path, record):
    doc = _envelope("geometric", {"geometry": Geometry.nominal().to_dict(), "mode": 1})
    doc["robot"] = record
    doc["sha256"] = model_file._digest(doc)
    with pytest.raises(ModelFileError, match="recorded robot: field") as exc:
        compensation.load_compensator(_crafted(tmp_path, "record.json", json.dumps(doc)))
    _one_line(exc.value)
