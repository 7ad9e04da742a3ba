"""The reference results of the RL benchmark (issue 26, item 4): the equal-budget supervised baseline
(``fourrrr.rl.supervised``), the runner and its page (``fourrrr.rl.reference``), and the benchmark's
mapping of a policy to its registered task."""

from __future__ import annotations

import json

import numpy as np
import pytest

import fourrrr  # noqa: F401  (registers the envs)
from fourrrr.errors import InputError
from fourrrr.model.description import DEFAULT_ROBOT, load_robot
from fourrrr.rl.benchmark import registered_task
from fourrrr.rl.reference import main, merge_figures
from fourrrr.rl.reference_page import aggregate, statements
from fourrrr.rl.reference_setup import GEOMETRIC_METHODS, RL_METHODS, SUPERVISED_METHODS, Task
from fourrrr.rl.supervised import SupervisedCompensator, collect, fit_error_model, input_columns

UM = 1e-3  # [mm]


def _plant(n: int, seed: int, bias_um: float) -> tuple[np.ndarray, np.ndarray]:
    """Observations of moves over the square and errors: a bias of ``bias_um`` in x that grows with the
    target's x (a planted target-dependent error), plus 1 µm noise."""
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-1, 1, (n, 10))
    err = np.zeros((n, 3))
    err[:, 0] = bias_um * UM * (1.0 + obs[:, 0]) + rng.normal(0, UM, n)
    err[:, 1] = rng.normal(0, UM, n)
    return obs, err


def test_the_fit_recovers_a_planted_error_and_falls_back_where_there_is_none():
    obs, err = _plant(2000, 0, 10.0)
    net, rep = fit_error_model(obs, err, "static", 0, DEFAULT_ROBOT)
    assert net is not None and not rep.fell_back
    assert rep.fit_um < 0.25 * rep.base_um  # the planted 10-20 µm leaves the ~1.4 µm noise
    noise_obs, noise = _plant(2000, 1, 0.0)
    null, rep0 = fit_error_model(noise_obs, noise, "history", 0, DEFAULT_ROBOT)
    # pure noise: the fit does not beat a zero correction on the held-out fifth, or only by a hair
    assert null is None or rep0.fit_um > 0.97 * rep0.base_um


def test_the_compensator_aims_at_target_minus_its_predicted_error():
    from fourrrr.compensation import load_compensator

    base = load_compensator("models/residual_mlp.json")
    obs, err = _plant(2000, 0, 10.0)
    net, _ = fit_error_model(obs, err, "static", 0, DEFAULT_ROBOT)
    comp = SupervisedCompensator(base, net, "static", DEFAULT_ROBOT)
    targets = np.array([[30.0, 0.0, 0.0], [-30.0, 30.0, 0.0]])
    pred = comp.predicted_error(targets)
    # the planted error grows with the target's x slot (x / 80 mm): 13.75 µm at x = 30, 6.25 at -30
    assert pred[0, 0] > pred[1, 0] > 0.0
    np.testing.assert_allclose(comp.command(targets), base.command(targets - pred), atol=0)
    none = SupervisedCompensator(base, None, "history", DEFAULT_ROBOT)
    np.testing.assert_array_equal(none.command(targets), base.command(targets))
    with pytest.raises(InputError, match="variant must be one of"):
        SupervisedCompensator(base, None, "oracle", DEFAULT_ROBOT)


def test_the_feedback_variant_reads_the_error_slots_and_needs_a_task_that_observes_them():
    assert list(input_columns("static", 4)) == [0, 1, 2]
    assert list(input_columns("history", 3)) == [0, 1, 2, 3, 4, 5]
    assert list(input_columns("feedback", 4)) == [0, 1, 2, 3, 4, 5, 10, 11, 12]
    obs, err = _plant(100, 0, 1.0)
    with pytest.raises(InputError, match="observe_error"):
        fit_error_model(obs, err, "feedback", 0, DEFAULT_ROBOT)


def test_collect_spends_exactly_its_budget_home_moves_included():
    from fourrrr.compensation import load_compensator

    base = load_compensator("models/residual_mlp.json")
    obs, err, spent = collect("FourRRR-v0", 300, 0, base=base, backend="analytic", episode_length=10)
    assert spent == 300
    # 64 robots: 64 first home moves, then every 11th measurement of a robot is its next episode's home move
    assert 300 - 64 - 30 <= len(obs) <= 300 - 64 and obs.shape[1] == 10 and err.shape == (len(obs), 3)
    again = collect("FourRRR-v0", 300, 0, base=base, backend="analytic", episode_length=10)
    np.testing.assert_array_equal(obs, again[0])


def test_tasks_are_read_from_the_registry_and_policies_find_theirs():
    assert Task.of("FourRRR-Backlash-v0").preset == "paper"
    assert Task.of("ThreeRRR-v0").robot.name == "3rrr-120"
    drift = Task.of("FourRRR-Drift-v0")
    assert drift.drift and "supervised, feedback" in drift.methods(SUPERVISED_METHODS)
    assert "supervised, feedback" not in Task.of("FourRRR-v0").methods(SUPERVISED_METHODS)
    assert drift.methods(GEOMETRIC_METHODS) == list(GEOMETRIC_METHODS)
    assert "geometric, tracking (ours)" not in Task.of("FourRRR-v0").methods(GEOMETRIC_METHODS)
    with pytest.raises(InputError, match="not a registered fourrrr task"):
        Task.of("CartPole-v1")
    assert registered_task(DEFAULT_ROBOT, "paper-no-backlash", False) is None  # the base id itself
    assert registered_task(DEFAULT_ROBOT, "paper", False) == "FourRRR-Backlash-v0"
    assert registered_task(DEFAULT_ROBOT, "paper-no-backlash", True) == "FourRRR-Drift-v0"
    assert registered_task(load_robot("3rrr-120"), "paper-no-backlash", False) == "ThreeRRR-v0"


def test_a_small_reference_run_writes_its_figures_page_and_plot(tmp_path, capsys):
    argv = ["--out", str(tmp_path), "--tasks", "FourRRR-v0", "--seeds", "0", "--budgets", "300", "600",
            "--methods", "PPO (SB3 defaults)", "supervised, static", "geometric, history (ours)",
            "--workers", "1"]  # fmt: skip
    assert main(argv) == 0
    figures = json.loads((tmp_path / "data" / "benchmark.json").read_text())
    rows = figures["rows"]
    assert {(r["method"], r["measurements"]) for r in rows} == {
        (m, b) for m in ("PPO (SB3 defaults)", "supervised, static", "geometric, history (ours)") for b in (300, 600)
    }
    for r in rows:
        want = 100.0 * (r["base_um"] - r["um"]) / (r["base_um"] - r["floor_um"])
        assert r["score"] == pytest.approx(want, rel=1e-12) and 0 < r["floor_um"] < r["base_um"]
        assert r["spent"] >= r["measurements"]
    assert len({r["base_um"] for r in rows}) == 1  # one seed: one base on one sequence for every method
    page = (tmp_path / "benchmark.md").read_text()
    assert "python -m fourrrr.rl.reference --out docs" in page and "| PPO (SB3 defaults) |" in page
    assert (tmp_path / "figures" / "benchmark_curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert statements(figures)[0].startswith("**FourRRR-v0**")
    # the page again from the JSON alone, the same text
    assert main(["--out", str(tmp_path / "again"), "--from-json", str(tmp_path / "data" / "benchmark.json")]) == 0
    assert (tmp_path / "again" / "benchmark.md").read_text() == page


def test_figures_of_several_runs_merge_only_on_one_protocol():
    one = {"seeds": [0], "budgets": [100], "backend": "analytic", "methods": ["a"], "rl_methods": {},
           "tasks": [{"env_id": "FourRRR-v0"}], "rows": [{"task": "FourRRR-v0", "method": "a", "seed": 0,
           "measurements": 100, "score": 1.0, "um": 1.0, "base_um": 2.0, "floor_um": 1.0}]}  # fmt: skip
    two = {**one, "tasks": [{"env_id": "ThreeRRR-v0"}], "methods": ["b", "a"],
           "rows": [{**one["rows"][0], "task": "ThreeRRR-v0", "method": "b"}]}  # fmt: skip
    merged = merge_figures([one, two])
    assert [t["env_id"] for t in merged["tasks"]] == ["FourRRR-v0", "ThreeRRR-v0"] and merged["methods"] == ["a", "b"]
    assert len(aggregate(merged)) == 2
    with pytest.raises(InputError, match="differ in budgets"):
        merge_figures([one, {**two, "budgets": [200]}])
    with pytest.raises(InputError, match="more than one file"):
        merge_figures([one, one])


def test_an_unknown_method_is_one_line(capsys):
    assert main(["--out", "/tmp/never", "--methods", "DQN"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--methods 'DQN'" in err and all(m in err for m in RL_METHODS)


def test_a_feedback_method_without_a_drift_task_is_one_line_not_an_empty_page(tmp_path, capsys):
    for method in ("geometric, tracking (ours)", "supervised, feedback"):
        argv = ["--out", str(tmp_path), "--tasks", "FourRRR-v0", "ThreeRRR-v0", "--methods", method]
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and f"--methods {method!r}" in err and "FourRRR-Drift-v0" in err
    assert not any(tmp_path.iterdir())  # nothing written


def test_a_stopped_run_resumes_from_its_journal_and_renders_what_it_has(tmp_path):
    """Each finished job is one journal line; a second run does not redo it, --no-run renders only what the
    journal holds, and a torn last line or a job of other budgets is not a job done."""
    from fourrrr.rl.reference import JOURNAL, run_reference

    journal = tmp_path / JOURNAL
    kw = dict(tasks=("FourRRR-v0",), methods=("supervised, static",), seeds=(0,), budgets=(200, 400), progress=False)
    first = run_reference(**kw, journal=journal)
    lines = journal.read_text().splitlines()
    assert len(lines) == 1 and json.loads(lines[0])["job"] == "supervised"
    again = run_reference(**kw, journal=journal)  # nothing left to run: the same figures, no new line
    assert again["rows"] == first["rows"] and len(journal.read_text().splitlines()) == 1
    with journal.open("a") as fh:
        fh.write('{"task": "FourRRR-v0", "job": "PPO (SB3 defaults)", "seed": 0, "rows": [')  # killed mid-line
    assert run_reference(**kw, journal=journal, run=False)["rows"] == first["rows"]
    other = run_reference(**{**kw, "budgets": (300,)}, journal=journal, run=False)
    assert other["rows"] == []  # the journal's job was run at other budgets


def test_the_shipped_page_journal_and_figures_agree(tmp_path):
    """docs/benchmark.md is what docs/data/benchmark.json renders to, and the journal a run of the page's
    command resumes from holds exactly those figures' rows: the command would run nothing and change nothing."""
    from pathlib import Path

    from fourrrr.rl.reference import JOURNAL, run_reference

    docs = Path(__file__).resolve().parents[1] / "docs"
    shipped = json.loads((docs / "data" / "benchmark.json").read_text())
    held = run_reference(
        tuple(t["env_id"] for t in shipped["tasks"]), tuple(shipped["methods"]), tuple(shipped["seeds"]),
        tuple(shipped["budgets"]), journal=docs / JOURNAL, run=False, progress=False,
    )  # fmt: skip
    assert held["rows"] == shipped["rows"]
    assert main(["--out", str(tmp_path), "--from-json", str(docs / "data" / "benchmark.json")]) == 0
    assert (tmp_path / "benchmark.md").read_text() == (docs / "benchmark.md").read_text()


def test_methods_are_compared_paired_by_seed():
    """Differences of the RMS error on each seed's same sequence, whose seeds' errors spread by µm (a
    seed's robot noise moves them all): 0.5, 0.6, 0.7 µm lower is a win (t = 10 > 4.3, the 95 % bound of
    3 seeds), 0.5, -0.3, 0.9 is not (t = 1.05), nor is no difference."""
    from fourrrr.rl.reference_page import _compare

    spread = [5.0, 8.0, 3.0]
    lower = {"a": [0.5, 0.6, 0.7], "b": [0.0, 0.0, 0.0], "c": [0.0, 0.0, 0.0], "d": [0.5, -0.3, 0.9]}
    rows = [{"task": "T", "method": m, "seed": s, "measurements": 100, "um": spread[s] - off[s]}
            for m, off in lower.items() for s in range(3)]  # fmt: skip
    figures = {"rows": rows}
    assert _compare(figures, "T", 100, "a", "b") == 1 and _compare(figures, "T", 100, "b", "a") == -1
    assert _compare(figures, "T", 100, "b", "c") == 0  # the same errors
    assert _compare(figures, "T", 100, "d", "b") == 0  # a mean of 0.37 µm with a standard error of 0.35
    assert _compare(figures, "T", 100, "a", "d") == 0  # 0, 0.9, -0.2: within its standard errors
