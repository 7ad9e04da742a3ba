"""The multi-robot study behind ``fourrrr report``: every method on many robots, cached, in parallel.

What it computes (all through the library code that ``training/train_residual.py`` runs, so the
numbers are the same for the same robot and seed):

- **featured robot**: the preset's embedded robot (``robot_seed=None``, noise seed
  ``featured_seed``): :func:`fourrrr.studies.story.run_story` (Table V on P1..P8 for every method),
  the ISO 9283 repeatability test (Table III), the identification of the paper's method and ours
  with standard deviations and identifiability (Table IV), and the true error maps of every method
  on a dense grid over the 160 mm square (Figs. 13–15). The maps need the compensators, which
  ``run_story`` does not return, so that job repeats the same campaign and
  :func:`fourrrr.studies.story.fit_all` (deterministic), checks that its held-out errors equal
  ``run_story``'s, and records the largest difference.
- **drawn robots** ``#0 .. #N-1`` (``robot_seed=k``, noise seed ``k``): ``run_story`` and ISO 9283 each.
  ``python training/train_residual.py --robot-seed k --seed k`` prints the same Table V.
- **learning curve**: :func:`fourrrr.studies.learning_curve.learning_curve`, one job per budget.
- **RL**: every ``models/*.json`` of kind ``"rl-policy"`` is evaluated (P1..P8 and the maps) on the
  robot it was trained for (its ``source`` metadata; none given: the embedded robot).
- **GESI** (Figs. 5–6) of the nominal geometry, the paper's Je.

Cache: one JSON per job under ``<out>/cache/`` (``robot-3-<key>.json``, ...), written atomically,
keyed by a hash of what that job depends on (preset, backend, plan, training budgets, code version =
a hash of the library's sources). Each entry records its key, the result and a SHA-256 of the
result; a rerun loads every finished job whose entry checks out (checksum, and the result has the
schema its job produces: :func:`fourrrr.studies.schemas.validate_result`), says on one stderr line which entry it does not
trust and why, and computes only the rest on an engine of :mod:`fourrrr.studies.engines` (a process
pool over the CPU cores, or a Dask cluster), with a tqdm bar over the finished jobs. Each job carries
what it reads (the robot description, the policy's files as bytes) and returns the code version it
ran; a result of other code than the driver's is refused. The cache stays on the driver. A job that
failed is not cached. The whole study, with the summary
statistics (mean ± std over robots, paired comparison against the paper's method), is saved as
``<out>/study.json``; the report writer reads only that file.
"""

from __future__ import annotations

import concurrent.futures as cf
import hashlib
import json
import os
import sys
import time
from collections.abc import Generator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

from fourrrr.console import bar_disabled, plural
from fourrrr.errors import JobError
from fourrrr.io.files import read_input_bytes, read_json_file
from fourrrr.io.model_file import MAX_SIDECAR_BYTES
from fourrrr.model.description import DEFAULT_ROBOT, RobotDescription, expect_robot
from fourrrr.rl.policy import KIND as RL_POLICY_KIND
from fourrrr.robots import NO_BACKLASH_PRESET
from fourrrr.studies import cache, engines
from fourrrr.studies.cache import (
    atomic_write_json,
    cache_entry,
    code_version,
    job_key,
    jsonable,
    load_cached,
    rl_code_version,
)
from fourrrr.studies.config import JobConfig, StudyConfig
from fourrrr.studies.jobs import job_curve, job_maps, job_rl, job_robot, model_bundle
from fourrrr.studies.rl_jobs import RL_TRAINED_POLICY, job_rl_train
from fourrrr.studies.schemas import job_failure, one_line, validate_result
from fourrrr.studies.stats import assemble

# --- RL policies on disk --------------------------------------------------------------------------


def find_policies(models_dir: str | os.PathLike, preset: str, robot: RobotDescription = DEFAULT_ROBOT) -> list[dict]:
    """``models/*.json`` files of kind ``rl-policy`` for ``robot`` (default the paper's): path, SHA-256 of
    the file (and of a weights file beside it of the same stem, if any), and the robot it is for
    (``source`` metadata, else the embedded). A policy recorded for another robot description is skipped."""
    from fourrrr.compensation import ModelFileError, read_model_file, recorded_robot
    from fourrrr.io.shipped import model_or_shipped

    desc = expect_robot(robot, "find_policies")

    # the repository's default models/ (a link) or, from a wheel installed elsewhere, the shipped models
    folder = (
        model_or_shipped(Path(models_dir) / "rl_policy.json").parent
        if Path(models_dir) == Path("models")
        else Path(models_dir)
    )
    out = []
    for p in sorted(folder.glob("*.json")):
        try:
            kind, payload = read_model_file(p)
        except ModelFileError:
            continue
        if kind != RL_POLICY_KIND:
            continue
        try:
            if recorded_robot(p) != desc:
                continue
        except ModelFileError:
            continue
        h = hashlib.sha256(read_input_bytes(p, "policy file", MAX_SIDECAR_BYTES))  # bounded, regular files only
        for side in sorted(p.parent.glob(p.stem + ".*")):
            if side != p and side.is_file():
                h.update(read_input_bytes(side, "policy file", MAX_SIDECAR_BYTES))
        raw_src = payload.get("source")
        src: dict[str, Any] = raw_src if isinstance(raw_src, dict) else {}
        # a file that records no preset is from before presets were recorded: the no-backlash robot's
        pol_preset = src.get("preset", NO_BACKLASH_PRESET)
        if pol_preset != preset:
            continue
        out.append(
            {
                "path": str(p),
                "sha256": h.hexdigest(),
                "robot_seed": src.get("robot_seed"),
                "seed": src.get("noise_seed", src.get("seed")),
                "source_given": bool(src),
            }
        )
    return out


# --- the study ----------------------------------------------------------------------------------


@dataclass
class Job:
    name: str
    fn: Any
    args: tuple
    key: str
    extra: dict = field(default_factory=dict)


def _robot_label(robot_seed) -> str:
    return "featured" if robot_seed is None else str(robot_seed)


def plan_jobs(cfg: StudyConfig, code: str | None = None) -> list[Job]:
    code = code or code_version()
    c = JobConfig.of(cfg)
    story_p = c.key_params("robot", "preset", "backend", "plan", "training", "iso_cycles")
    map_p = c.key_params("robot", "preset", "backend", "plan", "training", "map_grid", "map_half_width_mm")
    curve_p = c.key_params("robot", "preset", "backend", "training", "curve_seeds")
    jobs: list[Job] = []
    robots = [(None, cfg.featured_seed)] + [(k, k) for k in range(cfg.robots)]
    for rs, seed in robots:
        jobs.append(
            Job(
                f"robot-{_robot_label(rs)}",
                job_robot,
                (c, rs, seed),
                job_key("robot", {**story_p, "robot_seed": rs, "seed": seed}, code),
            )
        )
    jobs.append(
        Job(
            "maps-featured",
            job_maps,
            (c, None, cfg.featured_seed),
            job_key("maps", {**map_p, "robot_seed": None, "seed": cfg.featured_seed}, code),
        )
    )
    for b in cfg.curve_budgets:
        jobs.append(Job(f"curve-{b}", job_curve, (c, int(b)), job_key("curve", {**curve_p, "budget": int(b)}, code)))
    drawn = {None} | set(range(cfg.robots))
    if cfg.rl:  # a policy trained for every robot, in the study: models/ is not looked at
        for rs, seed in robots:
            jobs.append(
                Job(
                    f"rl-trained-{_robot_label(rs)}",
                    job_rl_train,
                    (c, rs, seed),
                    job_key(
                        "rl-train",
                        {
                            **map_p,
                            "rl_steps": int(cfg.rl_steps),
                            "robot_seed": rs,
                            "seed": seed,
                            "rl_code": rl_code_version(),
                        },
                        code,
                    ),
                    {"policy": {"path": RL_TRAINED_POLICY, "sha256": None, "robot_seed": rs, "seed": seed}},
                )
            )
    # a lab's instrument: the policies in models/ were trained on the paper's tracker, so none is looked for
    for pol in [] if cfg.rl or cfg.lab else find_policies(cfg.models_dir, cfg.preset, cfg.robot):
        rs = pol["robot_seed"]
        if rs not in drawn:
            continue
        seed = cfg.featured_seed if rs is None else rs
        if pol["seed"] is not None:
            seed = int(pol["seed"])
        jobs.append(
            Job(
                f"rl-{Path(pol['path']).stem}-{_robot_label(rs)}",
                job_rl,
                (c, model_bundle(pol["path"]), rs, seed),
                job_key(
                    "rl",
                    {**map_p, "robot_seed": rs, "seed": seed, "policy": pol["sha256"], "rl_code": rl_code_version()},
                    code,
                ),
                {"policy": pol},
            )
        )
    # longest first: keeps both cores busy to the end (a policy trained in the study takes minutes)
    order = {"maps": 0, "curve": 1, "robot": 2, "rl": 3}
    jobs.sort(
        key=lambda j: (
            -1 if j.name.startswith("rl-trained-") else order[j.name.split("-")[0]],
            -int(j.name.split("-")[1]) if j.name.startswith("curve") else 0,
        )
    )
    return jobs


def cache_path(out: Path, job: Job) -> Path:
    return out / "cache" / f"{job.name}-{job.key[:12]}.json"


def _warn(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _cached(out: Path, jobs: list[Job]) -> tuple[dict[str, dict], list[Job]]:
    """The jobs' valid cache entries by name, and the jobs to run (no entry, or one that is invalid:
    said on stderr, then recomputed)."""
    results: dict[str, dict] = {}
    todo: list[Job] = []
    for j in jobs:
        r, why = load_cached(cache_path(out, j), j)
        if why is not None:
            _warn(f"cache entry {cache_path(out, j)} is invalid ({why}); recomputing")
        if r is None:
            todo.append(j)
        else:
            results[j.name] = r
    return results, todo


def _finished(eng, todo: list[Job]) -> Generator[tuple[Job, cf.Future], None, None]:
    """(job, its future) as each job of ``todo`` finishes: a pool's in any order; in this process
    (:class:`engines.InProcess`) one after the other, each run only once the caller has handled the
    one before (cached it), so that an interrupted study keeps what it finished. Closing the
    generator cancels the pool's jobs not yet run."""
    if isinstance(eng.executor, engines.InProcess):
        for j in todo:
            yield j, eng.executor.submit(engines.run_job, j.fn, j.args)
        return
    futs = {eng.executor.submit(engines.run_job, j.fn, j.args): j for j in todo}
    try:
        for f in cf.as_completed(futs):
            yield futs[f], f
    finally:
        for f in futs:
            f.cancel()


def _run_jobs(
    eng, todo: list[Job], out: Path, results: dict[str, dict], n_jobs: int, driver_code: str, progress: bool, log
) -> dict[str, float]:
    """Run ``todo`` on the engine: each result checked against the driver's code and its schema, cached
    unless it failed, put into ``results``; returns each job's wall time [s]. On any error or
    interrupt the jobs not yet run are cancelled."""
    from tqdm import tqdm

    job_wall: dict[str, float] = {}
    bar = tqdm(
        total=n_jobs,
        initial=len(results),
        desc="study",
        unit="job",
        file=sys.stderr,
        disable=bar_disabled(progress),
    )
    done = _finished(eng, todo)
    try:
        for j, f in done:
            r = jsonable(engines.check_code(j.name, f.result(), driver_code))
            why = validate_result(j, r)
            if why is not None:  # a bug: the job and its schema disagree (see _result_validators)
                raise JobError(f"study job {j.name} returned a result unlike its schema ({why})")
            failure = job_failure(r)
            if failure is None:
                atomic_write_json(cache_path(out, j), cache_entry(j, r))
            else:
                log(f"study: {j.name} failed ({one_line(failure)}); not cached, tried again next run")
            results[j.name] = r
            job_wall[j.name] = float(r.get("wall_s") or 0.0)
            bar.set_postfix_str(j.name)
            bar.update(1)
    finally:
        done.close()  # the jobs not yet run are cancelled (an error, an interrupt) before the pool closes
        bar.close()
    return job_wall


def run_study(
    cfg: StudyConfig,
    out_dir: str | os.PathLike,
    *,
    workers: int | None = None,
    progress: bool = True,
    log=print,
    in_process: bool = False,
    engine: str | None = None,
    address: str | None = None,
) -> dict:
    """Run (or resume) the study, write ``<out>/study.json`` and return its content.

    engine: where the jobs run (:data:`fourrrr.studies.engines.ENGINES`; None: ``dask`` when an
    ``address`` is given, else ``local``); address: a running Dask scheduler's (``tcp://HOST:PORT``);
    workers: the local pool's processes (default: ``console.default_workers()``, ``$FOURRRR_WORKERS`` or the CPU cores) or the ``LocalCluster``'s (default 2).
    ``in_process``: the jobs run one after another in this process (the ``in-process`` engine)."""

    engine = engines.engine_name("in-process" if in_process else engine, address)
    out = Path(out_dir)  # made only once there is something to write: a failed start leaves nothing
    t0 = time.perf_counter()
    code = code_version()
    driver_code = cache.code_version()  # what the workers must run (``code``, the keys', may be pinned)
    jobs = plan_jobs(cfg, code)
    results, todo = _cached(out, jobs)
    summary = (
        f"study: {len(jobs)} jobs ({plural(cfg.robots, 'drawn robot')} + the embedded one, {len(cfg.curve_budgets)} "
        f"learning-curve budgets), {len(results)} cached, {len(todo)} to run"
    )
    job_wall: dict[str, float] = {}
    ran_on: dict = {"engine": engine, "workers": 0, "address": address}
    if not todo:
        log(summary)
    else:
        with engines.open_engine(engine, workers=workers, address=address, n_jobs=len(todo)) as eng:
            ran_on = engines.info(eng)
            log(f"{summary} on {eng.where}")
            (out / "cache").mkdir(parents=True, exist_ok=True)
            job_wall = _run_jobs(eng, todo, out, results, len(jobs), driver_code, progress, log)
    # reload through JSON so the study sees exactly what the cache holds
    results = json.loads(json.dumps(jsonable(results)))
    study = assemble(cfg, jobs, results, code)
    study["timing"] = {
        "wall_s": time.perf_counter() - t0,
        **ran_on,
        "cpu_count": os.cpu_count(),
        "jobs_total": len(jobs),
        "jobs_cached": len(jobs) - len(todo),
        "jobs_run": len(todo),
        "job_wall_s": job_wall,
    }
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "study.json", study)
    log(
        f"study: done in {study['timing']['wall_s']:.1f} s ({len(todo)} jobs run, "
        f"{len(jobs) - len(todo)} from cache) -> {out / 'study.json'}"
    )
    return cast(dict, read_json_file(out / "study.json", "study file"))
