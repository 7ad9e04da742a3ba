"""Reference results of the RL benchmark (issue 26, item 4): learning curves of SAC, TD3 and PPO
and of the equal-budget supervised baseline on each registered task, scored on the fixed protocol.

    python -m fourrrr.rl.reference --out docs        # docs/benchmark.md, its figure and its JSON

For each task (``reference_setup.REFERENCE_TASKS``), method (``RL_METHODS`` and the supervised
variants of :mod:`fourrrr.rl.supervised`) and seed: train (or collect and fit) on the task's robot, on top of the
task's base compensator, and score at each measurement budget of ``REFERENCE_BUDGETS`` on the
protocol of :mod:`fourrrr.rl.benchmark` (P1..P8, 20 random approaches each; seed s trains and is scored
on evaluation seed s): ``100 (e_base - e) / (e_base - e_floor)``, the floor the base's target-only floor.
An RL run is one run to the largest budget, scored at each budget as it passes it (its policy then, no
retraining); the supervised baseline fits on the first m measurements of one collection. Every
measurement counts, home moves included. ``--from-json`` renders the page from figures already run.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import sys
from pathlib import Path
from typing import Any

from fourrrr.console import MAX_TRAINING_SEED, OneLineParser, counting_int, run_reporting_errors
from fourrrr.errors import InputError
from fourrrr.rl.reference_jobs import geometric_job, rl_job, supervised_job
from fourrrr.rl.reference_setup import (
    GEOMETRIC_METHODS,
    MAX_BUDGET,
    REFERENCE_BACKEND,
    REFERENCE_BUDGETS,
    REFERENCE_SEEDS,
    REFERENCE_TASKS,
    RL_METHODS,
    SUPERVISED_METHODS,
    Task,
    method_kind,
    task_base,
)

__all__ = [
    "merge_figures",
    "run_reference",
]


#: Order of the jobs, cheapest first (CPU per 20,000-measurement run on one core, about): so that a run
#: cut short has whole rows of the cheap methods rather than a part of every one.
JOB_ORDER = ("geometric", "supervised", "PPO (SB3 defaults)", "SAC (ours)", "SAC (SB3 defaults)", "TD3 (SB3 defaults)")


CHEAP_JOBS = 4  # the first of JOB_ORDER run for every seed first; the costly ones seed by seed after


def _job_rank(tasks: tuple[str, ...]) -> Any:
    """The sort key of a job (task, name, seed, call): the cheap methods first, every seed; then the costly
    ones a seed at a time, so that a run cut short has each costly method on every task at seed 0."""

    def rank(job: tuple[Any, ...]) -> tuple[int, int, int, int, int]:
        order = JOB_ORDER.index(job[1]) if job[1] in JOB_ORDER else len(JOB_ORDER)
        if order < CHEAP_JOBS:
            return (0, 0, order, job[2], tasks.index(job[0]))
        return (1, job[2], order, 0, tasks.index(job[0]))

    return rank


def _journal_rows(journal: Path | None, budgets: tuple[int, ...]) -> dict[tuple[str, str, int], list[dict[str, Any]]]:
    """The rows of each job a journal records as done at these ``budgets``, by (task, job, seed); a later
    line of a job supersedes an earlier one (the job was run again, with more methods); a torn last line
    (a run killed while writing it) is not a job done, nor one of other budgets."""
    done: dict[tuple[str, str, int], list[dict[str, Any]]] = {}
    if journal is None or not journal.is_file():
        return done
    for line in journal.read_text(encoding="utf-8").splitlines():
        try:
            entry = json.loads(line)
        except json.JSONDecodeError:
            continue
        if entry.get("budgets") != list(budgets) or entry.get("backend") != REFERENCE_BACKEND:
            continue
        done[(entry["task"], entry["job"], int(entry["seed"]))] = entry["rows"]
    return done


def _job_of(method: str) -> str:
    """The job whose run gives ``method``'s rows: its own for an RL method, one per kind for the others."""
    kind = method_kind(method)
    return {"supervised": "supervised", "model-based": "geometric"}.get(kind, method)


def run_reference(
    tasks: tuple[str, ...] = REFERENCE_TASKS,
    methods: tuple[str, ...] = (*RL_METHODS, *SUPERVISED_METHODS, *GEOMETRIC_METHODS),
    seeds: tuple[int, ...] = REFERENCE_SEEDS,
    budgets: tuple[int, ...] = REFERENCE_BUDGETS,
    workers: int = 1,
    progress: bool = True,
    journal: Path | None = None,
    run: bool = True,
) -> dict[str, Any]:
    """Every (task, method, seed) of the grid, ``workers`` processes at once (each seeded: the figures do
    not depend on how many run at once), cheapest first (:data:`JOB_ORDER`). Returns the figures: ``rows``
    (one per task, method, seed and budget) and the settings they were run with.

    ``journal``: a JSON-lines file each finished job's rows are appended to; a job it already records
    (same task, method and seed; the caller keeps it to one protocol) is not run again, so a run that was
    stopped resumes where it stood. ``run=False``: only what the journal holds (the figures of a run
    stopped partway; the page says what is missing)."""
    from tqdm import tqdm

    from fourrrr.determinism import single_thread_pool

    known = (*RL_METHODS, *SUPERVISED_METHODS, *GEOMETRIC_METHODS)
    unknown = [m for m in methods if m not in known]
    if unknown:
        raise InputError(f"--methods {unknown[0]!r}: known are {', '.join(map(repr, known))}")
    if not (tasks and methods and seeds and budgets):
        raise InputError("tasks, methods, seeds and budgets: at least one each")
    task_list = [Task.of(t) for t in tasks]
    for m in methods:  # one that reads the last reading needs a task that observes it, or it is no run
        if not any(t.methods((m,)) for t in task_list):
            drift_ids = ", ".join(t for t in REFERENCE_TASKS if Task.of(t).drift)
            raise InputError(
                f"--methods {m!r} reads the last measured error, which none of --tasks observes "
                f"(a drift task does: {drift_ids})"
            )
    by_id = {t.env_id: t for t in task_list}
    bases = {t.env_id: task_base(t) for t in task_list}
    done = _journal_rows(journal, tuple(budgets))
    jobs: list[tuple[str, str, int, tuple[Any, ...]]] = []  # (task, job name, seed, the call)
    collections = {"supervised": supervised_job, "geometric": geometric_job}  # one job gives every variant
    for t in task_list:
        names = list(dict.fromkeys(_job_of(m) for m in t.methods(methods)))  # in order, each once
        for s in seeds:
            for name in names:
                rest = (int(s), tuple(budgets), bases[t.env_id])
                if name in collections:
                    call: tuple[Any, ...] = (collections[name], t.env_id, *rest)
                else:  # an RL method's own run
                    call = (rl_job, t.env_id, name, *rest)
                jobs.append((t.env_id, name, int(s), call))

    def covered(task: str, job: str, seed: int) -> bool:
        """Whether the journal's run of this job gave every asked method of it (a variant added since: no)."""
        have = {r["method"] for r in done.get((task, job, seed), [])}
        wanted = {m for m in by_id[task].methods(methods) if _job_of(m) == job}
        return (task, job, seed) in done and wanted <= have

    jobs = [j for j in jobs if not covered(*j[:3])] if run else []
    again = {j[:3] for j in jobs}
    rows = [r for key, got in done.items() if key not in again for r in got]
    jobs.sort(key=_job_rank(tasks))
    bar = tqdm(total=len(jobs), desc="reference runs", unit="run", file=sys.stderr, disable=not progress)
    with single_thread_pool(max(1, workers)) as ex:
        futures = {ex.submit(job[3][0], *job[3][1:]): job for job in jobs}
        for f in cf.as_completed(futures):
            task, name, seed, _ = futures[f]
            got = f.result()
            rows += got
            if journal is not None:  # one line per job, appended whole
                journal.parent.mkdir(parents=True, exist_ok=True)
                with journal.open("a", encoding="utf-8") as fh:
                    fh.write(
                        json.dumps(
                            {
                                "task": task,
                                "job": name,
                                "seed": seed,
                                "budgets": list(budgets),
                                "backend": REFERENCE_BACKEND,
                                "rows": got,
                            },
                            allow_nan=False,
                        )
                        + "\n"
                    )
            bar.update(1)
    bar.close()
    rows = [r for r in rows if r["method"] in methods and r["task"] in tasks and r["seed"] in seeds]
    rows.sort(key=lambda r: (tasks.index(r["task"]), methods.index(r["method"]), r["seed"], r["measurements"]))
    import platform

    return {
        "tasks": [{"env_id": t.env_id, "preset": t.preset, "robot": t.robot.name, "drift": t.drift} for t in task_list],
        "methods": list(methods),
        "rl_methods": {
            m: {k: list(v) if isinstance(v, tuple) else v for k, v in RL_METHODS[m].items()}
            for m in methods
            if m in RL_METHODS
        },
        "seeds": [int(s) for s in seeds],
        "budgets": [int(b) for b in budgets],
        "backend": REFERENCE_BACKEND,
        "machine": {"python": platform.python_version(), "platform": sys.platform, "workers": int(workers)},
        "rows": rows,
    }


JOURNAL = "data/benchmark.journal.jsonl"  # the finished jobs of a run, in its output folder: a stopped run resumes
FIGURE_KEYS = ("tasks", "methods", "seeds", "budgets", "backend", "rows")  # what a figures file holds
ROW_KEYS = ("task", "method", "seed", "measurements", "score", "um", "base_um", "floor_um")  # and each row


def _read_figures(path: str) -> dict[str, Any]:
    """A figures file this command wrote, checked: one line naming the file and what is wrong otherwise."""
    from fourrrr.io.files import read_json_file

    data = read_json_file(path, "reference figures")  # a FIFO, a huge file or not JSON: one line
    if not isinstance(data, dict):
        raise InputError(f"{path}: not a figures file of python -m fourrrr.rl.reference (a JSON object)")
    missing = [k for k in FIGURE_KEYS if k not in data]
    if missing:
        raise InputError(f"{path}: not a figures file of python -m fourrrr.rl.reference: no {', '.join(missing)}")
    for i, row in enumerate(data["rows"] if isinstance(data["rows"], list) else [None]):
        if not isinstance(row, dict) or any(k not in row for k in ROW_KEYS):
            raise InputError(f"{path}: rows[{i}] needs {', '.join(ROW_KEYS)}")
    if not all(isinstance(t, dict) and "env_id" in t for t in data["tasks"]):
        raise InputError(f"{path}: every task needs its env_id")
    return data


def merge_figures(parts: list[dict[str, Any]]) -> dict[str, Any]:
    """Figures of several runs as one: their tasks and methods in order of appearance, their rows; the
    runs must share seeds, budgets and backend (one protocol), and a task's rows come from one run."""
    if not parts:
        raise InputError("--from-json: at least one file")
    out = {**parts[0], "tasks": [], "methods": [], "rl_methods": {}, "rows": []}
    for p in parts:
        for key in ("seeds", "budgets", "backend"):
            if p[key] != parts[0][key]:
                raise InputError(f"--from-json: the files differ in {key} ({p[key]} against {parts[0][key]})")
        for t in p["tasks"]:
            if any(t["env_id"] == u["env_id"] for u in out["tasks"]):
                raise InputError(f"--from-json: task {t['env_id']} is in more than one file")
            out["tasks"].append(t)
        out["methods"] += [m for m in p["methods"] if m not in out["methods"]]
        out["rl_methods"].update(p.get("rl_methods", {}))
        out["rows"] += p["rows"]
    return out


def _main(args: argparse.Namespace) -> int:
    from fourrrr.io.files import atomic_write_text, check_output
    from fourrrr.rl.reference_page import FIGURE, JSON, PAGE, render

    out = Path(args.out)
    inputs = args.from_json or []
    outputs = (
        (PAGE, "benchmark page"),
        (FIGURE, "benchmark figure"),
        (JSON, "reference figures"),
        (JOURNAL, "journal"),
    )
    for name, what in outputs:
        check_output(out / name, what, inputs=inputs)  # every output, before any work or write
    if args.from_json:
        figures = merge_figures([_read_figures(p) for p in args.from_json])
        if len(args.from_json) > 1:
            check_output(out / JSON, "reference figures", inputs=args.from_json)
            atomic_write_text(out / JSON, json.dumps(figures, indent=1, allow_nan=False) + "\n")
            print(f"wrote {out / JSON}")
    else:
        journal = out / JOURNAL
        figures = run_reference(
            tuple(args.tasks),
            tuple(args.methods),
            tuple(args.seeds),
            tuple(args.budgets),
            args.workers,
            journal=journal,
            run=not args.no_run,
        )
        check_output(out / JSON, "reference figures")
        atomic_write_text(out / JSON, json.dumps(figures, indent=1, allow_nan=False) + "\n")
        print(f"wrote {out / JSON}")
    for path in render(figures, out):
        print(f"wrote {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    prog = "python -m fourrrr.rl.reference"
    parser = OneLineParser(prog=prog, description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--out", default="docs", help="folder of the page, its figure and its JSON (default docs)")
    parser.add_argument("--tasks", nargs="+", default=list(REFERENCE_TASKS), help="registered task ids")
    parser.add_argument(
        "--methods", nargs="+", default=[*RL_METHODS, *SUPERVISED_METHODS, *GEOMETRIC_METHODS], help="method names"
    )
    parser.add_argument(
        "--seeds", nargs="+", type=counting_int(0, MAX_TRAINING_SEED), default=list(REFERENCE_SEEDS), help="seeds"
    )
    parser.add_argument(
        "--budgets", nargs="+", type=counting_int(100, MAX_BUDGET), default=list(REFERENCE_BUDGETS), help="measurements"
    )
    parser.add_argument("--workers", type=counting_int(1, 256), default=2, help="processes at once")
    parser.add_argument(
        "--no-run",
        action="store_true",
        help="run nothing: the figures of the jobs the output folder's journal holds (a run stopped partway)",
    )
    parser.add_argument(
        "--from-json",
        nargs="+",
        help="render the page from these JSON files of figures instead of running (several: merged, in order)",
    )
    return run_reporting_errors(prog, _main, parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
