"""The multi-seed study ``python training/train_rl.py`` runs: train over seeds, test each policy
against its base, the floors, the table, save the first seed's policy."""

from __future__ import annotations

import concurrent.futures as cf
import os
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, cast

import numpy as np

from fourrrr.compensation import load_compensator
from fourrrr.console import default_workers
from fourrrr.determinism import single_thread_pool
from fourrrr.errors import InputError
from fourrrr.rl.actor import SQUASHED, PolicyNet, exported_algorithm
from fourrrr.rl.algos import algorithm_class
from fourrrr.rl.config import DEFAULT_BASE, DEFAULT_OUT, RLTrainConfig
from fourrrr.rl.evaluation import (
    APPROACHES,
    FLOOR_REPEATS,
    evaluate_approaches,
    oracle_floor,
    repeatability_floor,
    rms_stats,
    target_only_floor,
)
from fourrrr.rl.policy import policy_compensator
from fourrrr.rl.policy_file import save_policy, zip_bytes
from fourrrr.rl.training import train

__all__ = ["FLOOR_RATIO_LIMIT", "StudyResult", "TARGET_IMPROVEMENT", "format_table", "run_study"]

TARGET_IMPROVEMENT = 0.20  # the bar: the policy must beat its base by this fraction [-]
FLOOR_RATIO_LIMIT = 1.25  # base within this factor of the floor: a 20 % gain is out of reach [-]


@dataclass
class StudyResult:
    per_seed: list[dict] = field(default_factory=list)
    summary: dict = field(default_factory=dict)
    floor: dict = field(default_factory=dict)
    table: str = ""
    model_path: Path | None = None
    timings: dict = field(default_factory=dict)


def _mean_std(values: list[float]) -> tuple[float, float]:
    a = np.asarray(values, dtype=np.float64)
    return float(a.mean()), float(a.std(ddof=1)) if a.size > 1 else 0.0


def run_study(
    *,
    base_file: str | os.PathLike = DEFAULT_BASE,
    out: str | os.PathLike | None = DEFAULT_OUT,
    seeds: tuple[int, ...] = (0, 1, 2),
    approaches: int = APPROACHES,
    evaluate: bool = True,
    config: RLTrainConfig | None = None,
    quiet: bool = False,
    workers: int | None = None,
) -> StudyResult:
    """Train one policy per seed, evaluate each against its base on the same approaches, print a table.

    The seeds train in parallel, one process each, up to ``workers`` (default: ``$FOURRRR_WORKERS``, else the CPU count);
    each run is seeded, so the result does not depend on how many run at once.

    The policy of the first seed is saved to ``out`` (:func:`save_policy`: ``<stem>.json`` with the
    evaluation figures in its metadata, the actor's weights and the SB3 training zip beside it).
    """
    cfg = config or RLTrainConfig()
    algo = algorithm_class(cfg.algorithm)
    if out and exported_algorithm(algo) is None:
        raise InputError(
            f"a policy file holds {', '.join(SQUASHED)} actors, not {algo.__name__} "
            f"({cfg.algorithm}); train it without saving (out=None, --out '')"
        )
    if approaches < 1:
        raise InputError(f"approaches must be >= 1, got {approaches}")
    log = (lambda *a: None) if quiet else (lambda *a: print(*a, flush=True))
    t_start = time.perf_counter()
    res = StudyResult()
    saved: tuple[tuple[PolicyNet, bytes] | None, RLTrainConfig, dict] | None = None
    configs = [replace(cfg, seed=int(seed)) for seed in seeds]
    n_workers = max(1, min(len(configs), workers or default_workers()))
    jobs = [(str(base_file), c, approaches, evaluate, k == 0 and bool(out)) for k, c in enumerate(configs)]
    rows = _run_seeds(jobs, n_workers, log, evaluate)
    res.per_seed = [rows[k][0] for k in range(len(jobs))]
    if out:
        saved = (rows[0][1], configs[0], rows[0][0])
    if evaluate:
        res.floor = repeatability_floor(
            load_compensator(base_file, robot=cfg.robot, instrument=cfg.instrument),
            seed=0,
            preset=cfg.preset,
            backend=cfg.backend,
            robot=cfg.robot,
            robot_seed=cfg.robot_seed,
            setup=cfg.setup(),
        )
        res.summary = _summarise(res.per_seed)
        res.table = format_table(res, cfg, approaches)
        log(res.table)
    if saved is not None:
        policy, c, row = saved
        if policy is None:  # the first seed's job exports its policy whenever out is set
            raise RuntimeError("the first seed's training returned no policy to save, though out was given")
        actor, zdata = policy
        meta = _policy_meta(c, row, res, approaches, evaluate)
        res.model_path = Path(cast("str | os.PathLike", out)).with_suffix(".json")
        save_policy(
            actor,
            res.model_path,
            base_file=base_file,
            algorithm=c.algorithm,
            action_scale_rad=c.action_scale_rad,
            extra=meta,
            training_zip=zdata,
        )
        log(f"saved {res.model_path} (+ the actor's weights and the SB3 training zip beside it)")
    res.timings["total_s"] = time.perf_counter() - t_start
    log(f"(total {res.timings['total_s']:.0f} s)")
    return res


def _run_seeds(
    jobs: list, n_workers: int, log: Any, evaluate: bool
) -> dict[int, tuple[dict, tuple[PolicyNet, bytes] | None]]:
    """Each seed's job (:func:`_seed_job`), in this process or one process per seed (the seeds are
    independent and seeded: the rows do not depend on how many run at once); logged as they end."""
    rows: dict[int, tuple[dict, tuple[PolicyNet, bytes] | None]] = {}
    if n_workers == 1:
        for k, job in enumerate(jobs):
            rows[k] = _seed_job(*job)
            _log_seed(log, rows[k][0], evaluate)
        return rows
    with single_thread_pool(n_workers) as ex:
        futs = {ex.submit(_seed_job, *job): k for k, job in enumerate(jobs)}
        for f in cf.as_completed(futs):
            rows[futs[f]] = f.result()
            _log_seed(log, rows[futs[f]][0], evaluate)
    return rows


def _policy_meta(c: RLTrainConfig, row: dict, res: StudyResult, approaches: int, evaluate: bool) -> dict:
    """The saved policy's metadata: its training settings and env options, where it was trained, the
    measurements it cost and, when evaluated, the held-out figures of every seed."""
    meta = {
        "training": {
            **{k: v for k, v in c.settings().items() if k not in ("tensorboard", "progress")},
            "robot": c.robot_record(),
            "net_arch": list(c.net_arch),
        },
        "env_options": c.env_options(),
        "source": {
            "preset": c.preset,
            "robot_seed": c.robot_seed,
            "backend": c.backend,
            "note": (
                "trained in FourRRR-v0" if c.robot_record() is None else f"trained in PlanarRRR-v0 of {c.robot.name!r}"
            )
            + (
                " on the preset's embedded robot"
                if c.robot_seed is None
                else f" on robot #{c.robot_seed} of the preset"
            )
            + ("" if c.instrument_record() is None else f", read by instrument {c.instrument.name!r} in its frame"),
            **({} if c.instrument_record() is None else {"instrument": c.instrument_record()}),
        },
        "budget": {
            "env_steps": row["steps"],
            "measurements": row["measurements"],
            "relabelled_transitions": row.get("relabelled_transitions", 0),
            "note": "every env step (and every episode's home move) is one tracker measurement; "
            "hindsight twins are relabelled copies of those, no measurement",
        },
        "seed": int(c.seed),
    }
    if evaluate:
        meta["evaluation"] = {
            "approaches_per_point": approaches,
            "per_seed": _jsonable(res.per_seed),
            "summary": _jsonable(res.summary),
            "floor": _jsonable(res.floor),
        }
    return meta


def _seed_job(
    base_file: str, c: RLTrainConfig, approaches: int, evaluate: bool, want_policy: bool
) -> tuple[dict, tuple[PolicyNet, bytes] | None]:
    """Train one seed and test it (in a worker process): (row of figures, (the exported actor, the SB3
    zip) if wanted). The actor is exported here, from the live model, so that saving it never
    needs to unpickle the zip."""
    model, base, info = train(base_file, c)
    comp = policy_compensator(model, base, c.action_scale_rad, {"env_options": c.env_options()})
    row: dict[str, Any] = {"seed": int(c.seed), **info}
    if evaluate:
        t0 = time.perf_counter()
        ev = evaluate_approaches(
            {"base": base, "policy": comp},
            approaches=approaches,
            seed=int(c.seed),
            preset=c.preset,
            backend=c.backend,
            robot=c.robot,
            robot_seed=c.robot_seed,
            setup=c.setup(),
            drift=c.drift,  # a drift policy is tested on a drifting robot, move by move
        )
        row["eval_s"] = time.perf_counter() - t0
        for name, e in ev.items():
            for key in ("true", "measured"):
                row[f"{name}_{key}"] = rms_stats(e[key])
        row["base_target_only_floor"] = target_only_floor(ev["base"]["true"], ev["base"]["point"])
        if c.drift:  # what a compensator that knows the temperature could reach
            row["base_oracle_floor"] = oracle_floor(ev["base"]["true"], ev["base"]["shift"], ev["base"]["point"])
        row["improvement"] = 1.0 - row["policy_true"]["pos_rms_um"] / row["base_true"]["pos_rms_um"]
    return row, ((PolicyNet.from_sb3(model), zip_bytes(model)) if want_policy else None)


def _log_seed(log, row: dict, evaluate: bool) -> None:
    log(
        f"seed {row['seed']}: {row['measurements']} measurements, trained in {row['train_s']:.0f} s"
        + (
            f"; held-out RMS |δxy| base {row['base_true']['pos_rms_um']:.2f} µm -> policy "
            f"{row['policy_true']['pos_rms_um']:.2f} µm ({100 * row['improvement']:+.1f} %)"
            if evaluate
            else ""
        )
    )


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    return x


def _summarise(rows: list[dict]) -> dict:
    s: dict[str, Any] = {}
    for name in ("base", "policy"):
        for key in ("true", "measured"):
            for stat in ("pos_rms_um", "phi_rms_deg"):
                s[f"{name}_{key}_{stat}"] = _mean_std([r[f"{name}_{key}"][stat] for r in rows])
    s["improvement"] = _mean_std([r["improvement"] for r in rows])
    s["measurements"] = _mean_std([r["measurements"] for r in rows])
    s["relabelled_transitions"] = _mean_std([r.get("relabelled_transitions", 0) for r in rows])
    s["target_only_floor_pos_rms_um"] = _mean_std([r["base_target_only_floor"]["pos_rms_um"] for r in rows])
    return s


def format_table(res: StudyResult, cfg: RLTrainConfig, approaches: int) -> str:
    s, f = res.summary, res.floor
    n = len(res.per_seed)
    pm = lambda v, d=2: f"{v[0]:.{d}f} ± {v[1]:.{d}f}"  # noqa: E731
    lines = [
        f"Held-out test: P1..P8, {approaches} approaches each from random previous targets, open loop, "
        f"'{cfg.preset}' robot{'' if cfg.robot_record() is None else ' of ' + repr(cfg.robot.name)} "
        f"({cfg.backend}); mean ± std over {n} training seed(s)",
        f"{'':<26}{'RMS |δxy| true [µm]':>22}{'RMS δφ true [°]':>22}{'RMS |δxy| meas. [µm]':>24}",
        f"{'base compensator':<26}{pm(s['base_true_pos_rms_um']):>22}{pm(s['base_true_phi_rms_deg'], 5):>22}"
        f"{pm(s['base_measured_pos_rms_um']):>24}",
        f"{cfg.algorithm + ' policy + base':<26}{pm(s['policy_true_pos_rms_um']):>22}"
        f"{pm(s['policy_true_phi_rms_deg'], 5):>22}{pm(s['policy_measured_pos_rms_um']):>24}",
        f"improvement of the policy on its base (true |δxy| RMS): {100 * s['improvement'][0]:.1f} ± "
        f"{100 * s['improvement'][1]:.1f} %  (bar: {100 * TARGET_IMPROVEMENT:.0f} %)",
        f"measurement budget of the policy: {s['measurements'][0]:.0f} tracker measurements per seed "
        f"({cfg.total_timesteps} env steps + one home move per episode), on top of the base's 48"
        + (
            f"; plus {s['relabelled_transitions'][0]:.0f} hindsight twins (no measurements)"
            if s["relabelled_transitions"][0] > 0
            else ""
        ),
        f"repeatability floor (same path repeated {FLOOR_REPEATS}x, perfect deterministic model): "
        f"{f['true_pos_rms_um']:.2f} µm, {f['true_phi_rms_deg']:.5f}° true; "
        f"{f['measured_pos_rms_um']:.2f} µm measured",
        f"target-only floor (scatter about each point's mean over random approaches, base): "
        f"{pm(s['target_only_floor_pos_rms_um'])} µm",
        f"base / floor = {s['base_true_pos_rms_um'][0] / f['true_pos_rms_um']:.2f} "
        f"(a {100 * TARGET_IMPROVEMENT:.0f} % gain needs base/floor > {1 / (1 - TARGET_IMPROVEMENT):.2f}; "
        f"within {FLOOR_RATIO_LIMIT}x of the floor it is out of reach)",
    ]
    return "\n".join(lines)
