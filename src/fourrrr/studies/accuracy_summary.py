"""The accuracy study's summary (:mod:`fourrrr.studies.accuracy`): per setting and method the mean ± std
over the runs, its markdown table, and the compact record ``accuracy_summary.json`` (no raw errors)
from which the documentation's accuracy figures are rendered (``benchmarks/render.py``)."""

from __future__ import annotations

import math
from collections import Counter
from typing import Any

import numpy as np

from fourrrr.console import plural

FLOOR, ORACLE = "floor", "oracle"  # the study's two yardsticks, after the registry's methods
SUMMARY_VERSION = 1
SUMMARY_KEYS = ("held_single_um", "held_repeats_um", "held_bias_um", "dense_um", "dense_bias_um")
COVERAGE_AXES = ("x", "y", "both", "radial")


def _num(v: Any) -> float:
    return math.nan if v is None else float(v)


def summarise(result: dict) -> dict:
    """Per setting and method, over the runs (robots × noise seeds): mean and std of each RMS
    [µm], of dense / held-out (single passes, and bias parts) and of the ratios to the floor (held-out over the
    repeated moves, dense), plus the oracle's target-only floor. ``{setting: {method: {key: (mean, std)}}}``."""
    out: dict[str, dict] = {}
    for setting in result["config"]["settings"]:
        runs = [r for r in result["runs"] if r["setting"] == setting]
        if not runs:
            continue
        per: dict[str, dict[str, list[float]]] = {}
        for run in runs:
            fl = run["methods"][FLOOR]
            for k, rec in run["methods"].items():
                d = per.setdefault(k, {})
                vals = {key: _num(rec[key]) for key in SUMMARY_KEYS}
                vals["dense_over_held"] = vals["dense_um"] / vals["held_single_um"]
                # like with like: what the method leaves, without the one noise draw of 8 single passes
                vals["dense_over_held_bias"] = vals["dense_bias_um"] / vals["held_bias_um"]
                vals["held_over_floor"] = vals["held_repeats_um"] / _num(fl["held_repeats_um"])
                vals["dense_over_floor"] = vals["dense_um"] / _num(fl["dense_um"])
                vals["failed"] = float(rec["held_failed"] + rec["dense_failed"])
                for key, v in vals.items():
                    d.setdefault(key, []).append(v)
        stats = {k: {key: _mean_std(v) for key, v in d.items()} for k, d in per.items()}
        stats["_target_only"] = {"um": _mean_std([_num(r["oracle_target_only_um"]) for r in runs])}
        stats["_n"] = {"runs": (float(len(runs)), 0.0)}
        out[str(setting)] = stats
    return out


def _mean_std(v: list[float]) -> tuple[float, float]:
    a = np.asarray(v, dtype=np.float64)
    a = a[np.isfinite(a)]
    return (float(np.mean(a)), float(np.std(a))) if a.size else (math.nan, math.nan)


def _pm(ms: tuple[float, float], digits: int = 1) -> str:
    m, s = ms
    return "—" if not math.isfinite(m) else f"{m:.{digits}f} ± {s:.{digits}f}"


def _frame_text(config: dict) -> str:
    """Where the errors are: the tool point in an instrument's frame, when the study was read by one."""
    name = config.get("instrument")
    return "" if name is None else f" of the tool point in the frame of instrument {name!r} (setups drawn per robot)"


def format_table(result: dict) -> str:
    """Markdown tables, one per plan or budget: rows the methods, the floor and the oracle; mean ± std over runs."""
    labels, summary = result["labels"], summarise(result)
    reps = result["config"]["repeats"]
    blocks = []
    for setting, stats in summary.items():
        n = int(stats["_n"]["runs"][0])
        title = f"{setting} poses (Halton; 48: the paper's grid)" if setting.isdigit() else f"plan {setting}"
        lines = [
            f"**{title}**, {result['config']['preset']} preset, {plural(n, 'run')} (robots × noise seeds), "
            f"RMS |δ(x, y)| [µm], true errors{_frame_text(result['config'])}, mean ± std:",
            "",
            f"| method | held-out 1 pass | held-out {reps} moves | held-out bias | dense | dense bias "
            "| dense / held-out | dense / held-out, bias | ÷ floor held-out | ÷ floor dense | not commanded |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for k, st in stats.items():
            if k.startswith("_"):
                continue
            cells = [_pm(st[key]) for key in SUMMARY_KEYS]
            ratios = ("dense_over_held", "dense_over_held_bias", "held_over_floor", "dense_over_floor")
            cells += [_pm(st[key], 2) for key in ratios]
            cells.append(f"{st['failed'][0] * n:.0f}")
            lines.append(f"| {labels.get(k, k)} | " + " | ".join(cells) + " |")
        lines.append(
            f"\nOracle's target-only floor (scatter of its {reps} moves about each point's mean): "
            f"{_pm(stats['_target_only']['um'])} µm."
        )
        blocks.append("\n".join(lines))
    wall = result.get("wall_s")
    tail = f"\n\n(wall time {wall:.0f} s)" if isinstance(wall, (int, float)) else ""
    return "\n\n".join(blocks) + tail


def pooled_coverage(runs: list[dict], method: str, inside: bool = False) -> dict[str, Any] | None:
    """The coverage of ``method``'s predictive sigma pooled over ``runs`` (each run's fractions weighed
    by its rows): ``{"k": [...], "x": [...], "y": [...], "both": [...], "radial": [...], "n": rows}``, or
    None where no run recorded one. inside: the rows inside the compensator's domain only."""
    key = "coverage_inside" if inside else "coverage"
    covs = [r["methods"][method][key] for r in runs if key in r["methods"].get(method, {})]
    if not covs:
        return None
    n = np.array([c["n"] for c in covs], dtype=np.float64)
    out: dict[str, Any] = {"k": list(covs[0]["k"]), "n": int(n.sum())}
    for axis in COVERAGE_AXES:
        frac = np.array([c[axis] for c in covs], dtype=np.float64)  # (runs, ks)
        out[axis] = (n @ frac / max(n.sum(), 1.0)).tolist()
    return out


def summary_record(result: dict) -> dict[str, Any]:
    """The study in a few kB: its configuration and wall time, per setting and method every figure of
    :func:`summarise` as ``[mean, std]``, the coverage of each predictive sigma pooled over all runs,
    per noise seed and per robot, and what each learned model's cross-validation chose (counts)."""
    summary = summarise(result)
    settings: dict[str, Any] = {}
    for setting, stats in summary.items():
        runs = [r for r in result["runs"] if str(r["setting"]) == setting]
        methods = {k: {key: list(v) for key, v in st.items()} for k, st in stats.items() if not k.startswith("_")}
        coverage: dict[str, Any] = {}
        for k in methods:
            whole = pooled_coverage(runs, k)
            if whole is None:
                continue
            group = {
                "all": whole,
                "per_noise_seed": {
                    str(s): pooled_coverage([r for r in runs if r["noise_seed"] == s], k)
                    for s in sorted({r["noise_seed"] for r in runs})
                },
                "per_robot": {
                    str(s): pooled_coverage([r for r in runs if r["robot_seed"] == s], k)
                    for s in sorted({r["robot_seed"] for r in runs})
                },
            }
            coverage[k] = group
        chosen = {
            k: dict(Counter(str(r["methods"][k]["cv_chosen"]) for r in runs if "cv_chosen" in r["methods"][k]))
            for k in methods
        }
        per_seed = {
            str(s): summarise({**result, "runs": [r for r in runs if r["noise_seed"] == s]})[setting]
            for s in sorted({r["noise_seed"] for r in runs})
        }
        settings[setting] = {
            "runs": len(runs),
            "n_poses": runs[0]["n_poses"],
            "methods": methods,
            "target_only_um": list(stats["_target_only"]["um"]),
            "coverage": coverage,
            "cv_chosen": {k: v for k, v in chosen.items() if v},
            "per_noise_seed": {
                s: {k: {key: list(v) for key, v in st.items()} for k, st in ps.items() if not k.startswith("_")}
                for s, ps in per_seed.items()
            },
        }
    return {
        "version": SUMMARY_VERSION,
        "config": dict(result["config"]),
        "labels": result["labels"],
        "wall_s": result.get("wall_s"),
        "settings": settings,
    }
