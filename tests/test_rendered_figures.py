"""One number, one source: the benchmark figures of README.md and docs/ are rendered from
benchmarks/results.json (``python benchmarks/render.py``); a page edited by hand, or results
re-measured without rendering, fails here."""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _render():
    spec = importlib.util.spec_from_file_location("bench_render", ROOT / "benchmarks" / "render.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_every_rendered_block_matches_the_results(capsys):
    assert _render().main(["--check"]) == 0, capsys.readouterr().out


def test_a_figure_edited_by_hand_is_found(tmp_path, capsys):
    """The check reads the same pages: a results file with one figure changed makes them stale."""
    import json

    r = json.loads((ROOT / "benchmarks" / "results.json").read_text())
    r["env"]["throughput"][0]["steps_per_s"] *= 2
    f = tmp_path / "r.json"
    f.write_text(json.dumps(r))
    assert _render().main(["--check", "--results", str(f)]) == 1
    out = capsys.readouterr().out
    assert "README.md (benchmarks)" in out and "docs/environment.md (env-speed)" in out


def test_an_accuracy_figure_changed_in_its_study_summary_is_found(tmp_path, capsys):
    """The accuracy figures are rendered from the committed study summaries (docs/data/): one figure
    changed there makes README, docs/accuracy.md and docs/learned.md stale."""
    import json

    d = json.loads((ROOT / "docs" / "data" / "accuracy-paper48.json").read_text())
    d["settings"]["paper48"]["methods"]["mlp-structured"]["held_repeats_um"][0] += 1.0
    f = tmp_path / "a.json"
    f.write_text(json.dumps(d))
    assert _render().main(["--check", "--source", f"accuracy-paper48={f}"]) == 1
    out = capsys.readouterr().out
    for block in ("README.md (accuracy)", "docs/accuracy.md (accuracy-paper48)", "docs/learned.md (ten-robots)"):
        assert block in out, out
