"""The study's cache is checked before it is trusted: an entry whose result was edited, truncated,
written by an older fourrrr, or does not have the shape its job produces is reported on one
stderr line and recomputed; it never enters study.json and never crashes the study. A job that
failed is not cached.

One quick study (1 drawn robot, one learning-curve budget, no RL policy) is run once; each test
copies its cache, damages it and reruns, in this process (the cache is the driver's: which engine
ran a job does not enter it, tests/test_study_engines.py). The code version is pinned so that the keys do not move
when someone edits the sources while the tests run."""

from __future__ import annotations

import copy
import hashlib
import json
import shutil
from pathlib import Path

import pytest

pytest.importorskip("torch")

from study_numbers import without_clock  # noqa: E402

from fourrrr.studies import runner as study  # noqa: E402

# its module fixtures are built once: the whole file runs on one pytest-xdist worker
pytestmark = pytest.mark.xdist_group("test_study_cache")

PINNED_CODE = "test+pinned"


def _cfg(models_dir: Path) -> study.StudyConfig:
    # one curve budget and a 5 x 5 map: every kind of job, small enough to validate hundreds of times
    return study.StudyConfig.quick_config(robots=1, curve_budgets=(24,), map_grid=5, models_dir=str(models_dir))


def _numbers(x):
    """study.json without the wall-clock figures: what must not change when a job is recomputed."""
    return without_clock(x)


def _sha256(result) -> str:
    """The checksum the cache records: SHA-256 of the result's canonical JSON (sorted keys, no spaces)."""
    blob = json.dumps(result, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(blob.encode()).hexdigest()


@pytest.fixture(scope="module")
def pinned_code():
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(study, "code_version", lambda: PINNED_CODE)
        yield


@pytest.fixture(scope="module")
def clean(tmp_path_factory, pinned_code) -> tuple[Path, dict]:
    base = tmp_path_factory.mktemp("study")
    out = base / "clean"
    study.run_study(_cfg(base / "no-models"), out, in_process=True, progress=False, log=lambda *a: None)
    return out, json.loads((out / "study.json").read_text())


def _entry(cache: Path, job: str) -> Path:
    (path,) = cache.glob(f"{job}-*.json")
    return path


def _rerun(clean, tmp_path, capsys, damage) -> tuple[dict, list[str], Path]:
    """Copy the clean study's cache, ``damage(cache_dir)``, rerun: (study.json, stderr lines, out)."""
    src, _ = clean
    out = tmp_path / "out"
    shutil.copytree(src / "cache", out / "cache")
    damage(out / "cache")
    capsys.readouterr()
    got = study.run_study(_cfg(src.parent / "no-models"), out, in_process=True, progress=False, log=lambda *a: None)
    return got, capsys.readouterr().err.splitlines(), out


def _warnings(lines: list[str]) -> list[str]:
    return [ln for ln in lines if ln.startswith("cache entry ")]


def _edit(path: Path, fn, *, fix_checksum: bool) -> None:
    doc = json.loads(path.read_text())
    fn(doc["result"])
    if fix_checksum:
        doc["sha256"] = _sha256(doc["result"])
    path.write_text(json.dumps(doc, indent=1))


def test_an_edited_number_never_enters_the_study(clean, tmp_path, capsys):
    _, want = clean
    edited = {}

    def damage(cache):
        def halve(r):
            s = r["story"]["stats"]["paper"]
            s["pos_rms_mm"] = edited["v"] = s["pos_rms_mm"] * 0.5

        _edit(_entry(cache, "robot-0"), halve, fix_checksum=False)

    got, err, out = _rerun(clean, tmp_path, capsys, damage)
    warned = _warnings(err)
    assert len(warned) == 1, err
    assert str(_entry(out / "cache", "robot-0")) in warned[0] and "checksum" in warned[0]
    assert warned[0].endswith("; recomputing")
    assert got["robots"][0]["stats"]["paper"]["pos_rms_mm"] != edited["v"]
    assert _numbers(got) == _numbers(want)
    assert got["timing"]["jobs_run"] == 1
    # the recomputed entry is a good one again: the next run takes everything from the cache, silently
    capsys.readouterr()
    again = study.run_study(
        _cfg(clean[0].parent / "no-models"), out, in_process=True, progress=False, log=lambda *a: None
    )
    assert again["timing"]["jobs_run"] == 0 and not _warnings(capsys.readouterr().err.splitlines())


def test_entries_of_the_wrong_shape_are_recomputed_not_crashed_on(clean, tmp_path, capsys):
    """Checksums made to match (a writer that got the shape wrong): the schema check catches them."""
    _, want = clean

    def damage(cache):
        _edit(_entry(cache, "robot-0"), lambda r: r.pop("iso9283"), fix_checksum=True)
        _edit(
            _entry(cache, "robot-featured"),
            lambda r: r["story"]["stats"]["paper"].__setitem__("pos_rms_mm", "0.01"),
            fix_checksum=True,
        )

    got, err, out = _rerun(clean, tmp_path, capsys, damage)
    warned = _warnings(err)
    assert len(warned) == 2, err
    assert not any("Traceback" in ln for ln in err)
    for job, field in (("robot-0", "iso9283"), ("robot-featured", "story.stats.paper.pos_rms_mm")):
        (line,) = [w for w in warned if str(_entry(out / "cache", job)) in w]
        assert field in line, line
    assert _numbers(got) == _numbers(want)
    assert got["timing"]["jobs_run"] == 2


def test_unreadable_old_and_misfiled_entries_are_recomputed(clean, tmp_path, capsys):
    _, want = clean

    def damage(cache):
        robot0 = _entry(cache, "robot-0")
        robot0.write_text(robot0.read_text()[:200])  # half-written
        # exactly what fourrrr wrote before entries had a checksum: the right key, no checksum
        feat = _entry(cache, "robot-featured")
        doc = json.loads(feat.read_text())
        feat.write_text(json.dumps({"key": doc["key"], "job": doc["job"], "result": doc["result"]}))
        # another job's (valid) entry copied over this one's file
        curve = _entry(cache, "curve-24")
        other = json.loads(feat.read_text()) | {"key": json.loads(curve.read_text())["key"]}
        other["sha256"] = _sha256(other["result"])
        curve.write_text(json.dumps(other))

    got, err, _ = _rerun(clean, tmp_path, capsys, damage)
    warned = _warnings(err)
    assert len(warned) == 3, err
    assert all(w.endswith("; recomputing") and " is invalid (" in w for w in warned)
    assert _numbers(got) == _numbers(want)
    assert got["timing"]["jobs_run"] == 3


def test_every_fresh_result_passes_and_every_missing_field_or_wrong_type_fails(clean):
    """The per-kind schemas accept what the jobs produced and reject each field taken away or of the
    wrong type (dicts with free keys, such as timings, excepted: a missing timing is fine)."""
    src, _ = clean
    cfg = _cfg(src.parent / "no-models")
    free = {"timings", "uncertainty", "rms_um"}
    jobs = study.plan_jobs(cfg, PINNED_CODE)
    assert {j.name.split("-")[0] for j in jobs} == {"robot", "maps", "curve"}
    for job in jobs:
        result = json.loads(study.cache_path(src, job).read_text())["result"]
        assert study.validate_result(job, result) is None, job.name

        def walk(node, where, name):
            """(container, key or index, path, container's own key) of every dict field and first list item."""
            if isinstance(node, dict):
                for k in list(node):
                    yield node, k, f"{where}.{k}".lstrip("."), name
                    yield from walk(node[k], f"{where}.{k}", k)
            elif isinstance(node, list) and node:
                yield node, 0, f"{where}[0]".lstrip("."), name
                yield from walk(node[0], f"{where}[0]", name)

        r = copy.deepcopy(result)
        n_checked = 0
        for parent, k, where, name in list(walk(r, "", None)):
            v = parent[k]
            if isinstance(parent, dict) and name not in free:
                del parent[k]
                why = study.validate_result(job, r)
                parent[k] = v
                assert why is not None and k in why, (job.name, where, why)
            parent[k] = {"not": "this"} if not isinstance(v, dict) else [1]
            why = study.validate_result(job, r)
            parent[k] = v
            assert why is not None, (job.name, where)
            n_checked += 1
        assert study.validate_result(job, r) is None
        assert n_checked > 10, job.name


def test_a_failed_job_is_not_cached(clean, tmp_path, monkeypatch):
    """An RL policy that cannot be loaded (here: its file is gone by the time the job runs): the job
    reports the error in study.json, nothing is cached for it, and the next run tries again."""
    src, _ = clean
    gone = tmp_path / "models" / "gone.json"
    fake = {"path": str(gone), "sha256": "0" * 64, "robot_seed": None, "seed": None, "source_given": False}
    monkeypatch.setattr(study, "find_policies", lambda models_dir, preset, robot=None: [fake])
    out = tmp_path / "out"
    shutil.copytree(src / "cache", out / "cache")
    cfg = _cfg(src.parent / "no-models")
    got = study.run_study(cfg, out, in_process=True, progress=False, log=lambda *a: None)
    (name,) = got["rl"]["results"]
    assert got["rl"]["results"][name]["error"], got["rl"]["results"][name]
    assert got["timing"]["jobs_run"] == 1
    assert not list((out / "cache").glob("rl-*.json"))
    again = study.run_study(cfg, out, in_process=True, progress=False, log=lambda *a: None)
    assert again["timing"]["jobs_run"] == 1 and again["rl"]["results"][name]["error"]


def test_a_policy_of_another_robot_is_not_in_the_study(tmp_path):
    """``find_policies`` keeps the RL policies recorded for the study's robot: the shipped policy (the
    paper's 4RRR) is found for that robot and skipped for the 3RRR."""
    import shutil

    from fourrrr.io.shipped import shipped_model
    from fourrrr.model.description import shipped_robot

    src = shipped_model("rl_policy.json")
    for p in src.parent.glob("rl_policy*"):
        shutil.copy(p, tmp_path / p.name)
    for p in src.parent.glob("residual_mlp*"):
        shutil.copy(p, tmp_path / p.name)
    paper = study.find_policies(tmp_path, "paper-no-backlash")  # the robot it was trained on
    assert [Path(p["path"]).name for p in paper] == ["rl_policy.json"]
    assert study.find_policies(tmp_path, "paper-no-backlash", shipped_robot("3rrr-120")) == []
    assert study.find_policies(tmp_path, "paper") == []  # not a policy of the robot with the dead band


def test_a_fifo_or_a_link_to_dev_zero_in_the_cache_is_an_invalid_entry_not_a_hang(tmp_path):
    """Issue 28, class 6: a cache entry replaced by a FIFO hung the report; one linked to /dev/zero was
    read until MemoryError. Entries are read by the bounded, regular-file reader."""
    import os
    from types import SimpleNamespace

    from fourrrr.studies.cache import load_cached

    job = SimpleNamespace(name="robot-0", key="k")
    fifo = tmp_path / "robot-0-fifo.json"
    os.mkfifo(fifo)
    zero = tmp_path / "robot-0-zero.json"
    zero.symlink_to("/dev/zero")
    for path, kind in ((fifo, "a FIFO"), (zero, "a character device")):
        result, why = load_cached(path, job)
        assert result is None and why is not None and kind in why and "not a regular file" in why, why
    assert load_cached(tmp_path / "absent.json", job) == (None, None)


def test_a_models_dir_that_is_not_a_folder_is_refused_before_any_work(tmp_path, capsys):
    """Issue 28, class 6: --models-dir /dev/zero was silently ignored and the report written without its RL row."""
    from fourrrr.cli import main

    out = tmp_path / "r"
    assert main(["report", "--quick", "--models-dir", "/dev/zero", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--models-dir /dev/zero: not a folder" in err
    assert not out.exists()


def test_a_study_file_that_is_a_fifo_or_no_json_is_one_line_not_a_hang(tmp_path):
    """Issue 28, class 6: study.json and an accuracy result were read with read_text(): a FIFO there hung."""
    import os

    from fourrrr.errors import PathError
    from fourrrr.studies.accuracy import read_result
    from fourrrr.studies.report import write_report

    os.mkfifo(tmp_path / "study.json")
    with pytest.raises(PathError, match="study file: it is a FIFO, not a regular file"):
        write_report(tmp_path)
    (tmp_path / "result.json").write_text("{not json")
    with pytest.raises(PathError, match="accuracy study result is not JSON"):
        read_result(tmp_path / "result.json")
    assert not (tmp_path / "report.md").exists()


def test_a_study_in_one_process_keeps_the_jobs_it_finished_when_interrupted(clean, tmp_path, monkeypatch):
    """With one worker the jobs run in the command's own process, one at a time, each cached before the
    next starts: Ctrl-C during the second of three jobs to run leaves the first one's entry, and the
    rerun computes only the two it did not finish."""
    from fourrrr.studies import engines

    src, want = clean
    cfg = _cfg(src.parent / "no-models")
    out = tmp_path / "out"
    shutil.copytree(src / "cache", out / "cache")
    for job in ("robot-0", "curve-24", "robot-featured"):  # three jobs to run again
        _entry(out / "cache", job).unlink()
    real, calls = engines.run_job, []

    def interrupted_second(fn, args):
        calls.append(fn.__name__)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(fn, args)

    monkeypatch.setattr(engines, "run_job", interrupted_second)
    with pytest.raises(KeyboardInterrupt):
        study.run_study(cfg, out, workers=1, progress=False, log=lambda *a: None)
    assert len(calls) == 2  # the third job was never started
    assert len(list((out / "cache").glob("*.json"))) == 2  # the one finished beside the maps' entry
    monkeypatch.setattr(engines, "run_job", real)
    got = study.run_study(cfg, out, workers=1, progress=False, log=lambda *a: None)
    assert got["timing"]["jobs_run"] == 2
    assert (got["timing"]["engine"], got["timing"]["workers"]) == ("local", 1)
    assert _numbers(got) == _numbers(want)
