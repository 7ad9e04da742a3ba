"""The study's summary: per-robot tables, mean ± std over robots, the paired comparison with the
paper's method, the paper's own tables; :func:`assemble` builds ``study.json``'s content."""

from __future__ import annotations

from typing import Any

import numpy as np

from fourrrr.compensation.registry import BEFORE, REFERENCE, fitted_methods, labels
from fourrrr.rl.plugin import RL_METHOD
from fourrrr.studies.cache import array_from_json, jsonable
from fourrrr.studies.config import STUDY_FORMAT, StudyConfig
from fourrrr.studies.jobs import finite_stats

#: The paper's Table IV as printed (rows in its order; its units), chains 1..4.
PAPER_TABLE_IV = {
    "dalpha": ("mrad", (0.0029, -0.0014, -0.0055, -0.0012)),
    "dL1": ("µm", (0.1426, 0.3109, -0.4371, -0.2113)),
    "dL2": ("µm", (-0.0037, 0.0008, 0.0106, 0.0023)),
    "dL3": ("µm", (0.2472, -0.1441, -0.2861, -0.0728)),
    "dbeta": ("mrad", (0.1748, 0.0807, 0.2024, -0.0515)),
    "dXO": ("µm", (0.1748, 0.0087, 0.2022, 0.0515)),
    "dYO": ("µm", (0.1219, -0.0707, -0.1332, -0.0199)),
}


def _mean_std(v: list[float]) -> dict:
    a = np.asarray([x for x in v if x is not None], dtype=np.float64)
    if a.size == 0:
        return {"n": 0, "mean": None, "std": None, "min": None, "max": None}
    return {
        "n": int(a.size),
        "mean": float(a.mean()),
        "std": float(a.std(ddof=1)) if a.size > 1 else None,
        "min": float(a.min()),
        "max": float(a.max()),
    }


def paired(values: dict[str, list[float]], reference: str = REFERENCE) -> dict:
    """Per method: differences to ``reference`` robot by robot (mean ± std), robots where the method
    is lower (better), a paired t-test and a Wilcoxon signed-rank p-value (two-sided)."""
    from scipy import stats

    ref = np.asarray(values[reference], dtype=np.float64)
    out = {}
    for k, v in values.items():
        a = np.asarray(v, dtype=np.float64)
        ok = np.isfinite(a) & np.isfinite(ref)
        d = a[ok] - ref[ok]
        res = {
            "n": int(d.size),
            **{f"diff_{s}": x for s, x in _mean_std(d.tolist()).items() if s != "n"},
            "wins": int(np.sum(d < 0)),
            "t_p": None,
            "wilcoxon_p": None,
        }
        if k != reference and d.size >= 2 and np.any(d != 0):
            with np.errstate(all="ignore"):
                t = stats.ttest_rel(a[ok], ref[ok])
            res["t_p"] = float(t.pvalue) if np.isfinite(t.pvalue) else None
            try:
                res["wilcoxon_p"] = float(stats.wilcoxon(d).pvalue)
            except ValueError:
                pass
        out[k] = res
    return out


SUMMARY_FIELDS = ("pos_rms_mm", "pos_max_mm", "dx_range_mm", "dy_range_mm", "dphi_abs_max_deg", "dphi_rms_deg")


def _reductions(stats: dict) -> dict:
    """Range reduction of each method against ``before``, per DOF [%] (methods with no figures left out)."""
    from fourrrr.evaluation.metrics import ErrorStats, reduction_pct

    fields = set(ErrorStats.__dataclass_fields__)
    b = ErrorStats(**{f: v for f, v in stats[BEFORE].items() if f in fields})
    return {
        k: reduction_pct(b, ErrorStats(**{f: v for f, v in s.items() if f in fields}))
        for k, s in stats.items()
        if k != BEFORE and s.get("n")
    }


def _featured_record(cfg: StudyConfig, featured: dict, maps: dict, rl_jobs: list) -> dict:
    """The featured robot: its Table V blocks (held-out P1..P8 as run_story scored them, the dense
    calibration square, the paper's 120 mm, and the whole map square, by method, its RL policy's
    where the study has one), its maps, identification and repeatability."""
    desc = cfg.robot
    calib_half = cfg.robot.workspace.calibration_half_width_mm
    feat_stats = dict(featured["story"]["stats"])
    grid = np.asarray(maps["grid"])
    inner = (np.abs(grid[:, 0]) <= calib_half + 1e-9) & (np.abs(grid[:, 1]) <= calib_half + 1e-9)
    dense_stats, full_stats = {}, {}
    for k, e in maps["maps"].items():
        e = array_from_json(e)
        dense_stats[k] = finite_stats(e[inner])
        full_stats[k] = finite_stats(e)
    rl_featured = None
    for _j, r in rl_jobs:
        if r.get("robot_seed") is None and r.get("stats") is not None and rl_featured is None:
            rl_featured = r
            feat_stats[RL_METHOD] = r["stats"]
            if r.get("map") is not None:
                e = array_from_json(r["map"])
                dense_stats[RL_METHOD] = finite_stats(e[inner])
                full_stats[RL_METHOD] = finite_stats(e)
    refit_diff = max(
        float(np.max(np.abs(np.asarray(maps["held_out_refit"][k]) - np.asarray(featured["story"]["errors"][k]))))
        for k in fitted_methods()
    )
    return {
        "robot": f"{desc.name}, {cfg.preset} (embedded)" if desc.name != "paper-4rrr" else f"{cfg.preset} (embedded)",
        "seed": cfg.featured_seed,
        "held_out": {
            "stats": feat_stats,
            "reduction_pct": _reductions(feat_stats),
            "errors": {
                **featured["story"]["errors"],
                **({RL_METHOD: rl_featured["errors"]} if rl_featured else {}),
            },
            "uncertainty": featured["story"]["uncertainty"],
        },
        "dense120": {"stats": dense_stats, "reduction_pct": _reductions(dense_stats)},
        "full160": {"stats": full_stats, "reduction_pct": _reductions(full_stats)},
        "maps": {
            "grid": maps["grid"],
            "n_grid": cfg.map_grid,
            "half_width_mm": cfg.map_half_width(),
            "errors": {
                **maps["maps"],
                **({RL_METHOD: rl_featured["map"]} if rl_featured and rl_featured.get("map") else {}),
            },
            "calibration_targets": maps["calibration_targets"],
        },
        "refit_max_diff_mm": refit_diff,
        "identification": maps["identification"],
        "true_errors": maps["true_errors"],
        "iso9283": featured["iso9283"],
        "story_table": featured["story"]["table"],
        "timings": featured["story"]["timings"],
    }


def _robot_summary(cfg: StudyConfig, drawn: list[dict], rl_by_robot: dict) -> tuple[list[str], dict, dict]:
    """Over the drawn robots: the methods shown (RL where a drawn robot has a policy), each figure's
    mean ± std by method, and the paired comparison of the RMS position error with the paper's."""
    methods = list(fitted_methods())
    if any(k in rl_by_robot for k in range(cfg.robots)):
        methods.append(RL_METHOD)
    per_robot: dict[str, dict[str, list]] = {f: {m: [] for m in methods} for f in SUMMARY_FIELDS}
    for k, r in enumerate(drawn):
        for m in methods:
            s = r["story"]["stats"].get(m) if m != RL_METHOD else (rl_by_robot.get(k) or {}).get("stats")
            for f in SUMMARY_FIELDS:
                per_robot[f][m].append(None if s is None else s[f])
    summary = {f: {m: _mean_std(v) for m, v in per_robot[f].items()} for f in SUMMARY_FIELDS}
    pr = {m: [np.nan if x is None else x for x in v] for m, v in per_robot["pos_rms_mm"].items()}
    return methods, summary, paired(pr) if cfg.robots else {}


def _iso_summary(drawn: list[dict]) -> dict:
    """ISO 9283 l̄ and 3S per test point, mean ± std over the drawn robots [mm]."""
    iso_rows = np.array([r["iso9283"]["l_bar_mm"] for r in drawn]) if drawn else np.zeros((0, 6))
    iso3 = np.array([r["iso9283"]["three_s_mm"] for r in drawn]) if drawn else np.zeros((0, 6))
    return {
        "l_bar_mm": [_mean_std(iso_rows[:, j].tolist()) for j in range(iso_rows.shape[1])],
        "three_s_mm": [_mean_std(iso3[:, j].tolist()) for j in range(iso3.shape[1])],
    }


def _learning_curve(cfg: StudyConfig, results: dict[str, dict]) -> dict[str, Any]:
    """The curve jobs' held-out RMS [µm] by budget and method, with mean ± std."""
    curve: dict[str, Any] = {"budgets": [], "rms_um": {}}
    for b in cfg.curve_budgets:
        r = results[f"curve-{b}"]
        curve["budgets"].append(int(b))
        for m, v in r["rms_um"].items():
            curve["rms_um"].setdefault(m, []).append(v)
    curve["summary"] = {m: [_mean_std(v) for v in vs] for m, vs in curve["rms_um"].items()}
    return curve


def _gesi_tables(cfg: StudyConfig) -> dict:
    """The paper's Figs. 5 and 6 (GESI) of the robot's nominal geometry."""
    from fourrrr.calibration.sensitivity import FIG5_SETTINGS, FIG6_SETTINGS, gesi
    from fourrrr.model.geometry import Geometry

    out = {}
    for key, (deg, mm) in (("fig5", FIG5_SETTINGS), ("fig6", FIG6_SETTINGS)):
        g = gesi(Geometry.nominal(cfg.robot), np.radians(deg), mm, n_grid=cfg.gesi_grid)
        out[key] = {
            "values": g.values,
            "angle_error_deg": deg,
            "length_error_mm": mm,
            "n_grid": g.n_grid,
            "half_width_mm": g.half_width_mm,
            "weighted": g.weighted,
            "dalpha_share": [g.dalpha_share(i) for i in range(3)],
            "dominant_chains": [list(g.dominant_chains(i)) for i in range(3)],
            "top_sources": [g.top_sources(i) for i in range(3)],
        }
    return out


def assemble(cfg: StudyConfig, jobs: list, results: dict[str, dict], code: str) -> dict:
    """Everything the report shows, from the job results: per-robot tables and the summaries."""
    from fourrrr.model.geometry import Geometry

    desc = cfg.robot
    featured = results["robot-featured"]
    drawn = [results[f"robot-{k}"] for k in range(cfg.robots)]
    maps = results["maps-featured"]
    rl_jobs = [(j, results[j.name]) for j in jobs if j.name.startswith("rl-")]
    rl_by_robot = {r.get("robot_seed"): r for _, r in rl_jobs if r.get("stats") is not None}
    methods, summary, paired_rms = _robot_summary(cfg, drawn, rl_by_robot)
    rl_info = {
        "policies": [j.extra["policy"] for j, _ in rl_jobs],
        "results": {
            j.name: {k: r.get(k) for k in ("policy", "robot_seed", "seed", "stats", "error", "map_error")}
            for j, r in rl_jobs
        },
    }
    from fourrrr.evaluation.metrics import PAPER_TABLE_V
    from fourrrr.evaluation.repeatability import PAPER_TABLE_III
    from fourrrr.measure import test_points

    return jsonable(
        {
            "paper_reference": {"table_iii": PAPER_TABLE_III, "table_iv": PAPER_TABLE_IV, "table_v": PAPER_TABLE_V},
            "format": STUDY_FORMAT,
            "config": cfg.to_dict(),
            "robot": desc.to_dict(),
            "code_version": code,
            "labels": labels(),
            "param_names": list(Geometry.nominal(desc).param_names),
            "test_points": test_points(desc),
            "featured": _featured_record(cfg, featured, maps, rl_jobs),
            "robots": [
                {
                    "robot_seed": r["robot_seed"],
                    "seed": r["seed"],
                    "stats": r["story"]["stats"],
                    "rl_stats": (rl_by_robot.get(k) or {}).get("stats"),
                    "iso9283": r["iso9283"],
                    "timings": r["story"]["timings"],
                }
                for k, r in enumerate(drawn)
            ],
            "methods": methods,
            "summary": summary,
            "paired_pos_rms": paired_rms,
            "iso_summary": _iso_summary(drawn),
            "learning_curve": _learning_curve(cfg, results),
            "gesi": _gesi_tables(cfg),
            "rl": rl_info,
        }
    )
