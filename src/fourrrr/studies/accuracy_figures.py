"""The accuracy study's figures (:mod:`fourrrr.studies.accuracy`): PNG via matplotlib's Agg
``Figure`` (no pyplot state), each with its data as JSON beside it.

- ``accuracy_methods.png`` (a plan study): per method, held-out (repeated moves) and dense-grid RMS
  with their bias parts, the fit floor and the oracle's target-only floor drawn across;
- ``accuracy_curve.png`` (a budget study): held-out and dense-grid RMS against the budget per
  method, mean ± std over the runs; the fit floor per budget as a line, the oracle's target-only
  floor as a band;
- ``accuracy_coverage.png`` (where a method predicts a sigma): empirical coverage of the true
  dense-grid error against k sigma beside the Gaussian references, and |err| against sigma_r.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from fourrrr.studies.accuracy_summary import FLOOR, ORACLE, summarise

FIG_DPI = 110
FLOOR_COLOUR, ORACLE_COLOUR = "#000000", "#7f7f7f"
UM_PER_MM = 1e3


def _colour(k: str) -> str | None:
    from fourrrr.compensation import METHODS

    return METHODS[k].colour if k in METHODS else {FLOOR: FLOOR_COLOUR, ORACLE: ORACLE_COLOUR}.get(k)


def _save(fig: Any, data: dict, path: Path) -> list[Path]:
    from fourrrr.io.files import atomic_write_text, save_figure
    from fourrrr.studies.accuracy import plain_json

    fig.tight_layout()
    save_figure(fig, path, dpi=FIG_DPI)
    side = path.with_suffix(".json")
    atomic_write_text(side, json.dumps(plain_json(data), indent=1), "figure data")
    return [path, side]


def _band(ax: Any, mean: float, std: float, label: str) -> None:
    """A horizontal floor: its mean as a line, ± std as a band (a single noise seed gives std ~0)."""
    ax.axhline(mean, color=ORACLE_COLOUR, lw=2, label=label)
    ax.axhspan(mean - std, mean + std, color=ORACLE_COLOUR, alpha=0.3)


def methods_figure(result: dict, path: Path) -> list[Path]:
    """One group of bars per method (log scale), for the first plan of the study."""
    from matplotlib.figure import Figure

    summary = summarise(result)
    setting = next(iter(summary))
    st = {k: v for k, v in summary[setting].items() if not k.startswith("_")}
    keys = [k for k in st if k != "before"]  # the uncalibrated robot is off this scale
    bars = (
        ("held_repeats_um", f"held-out, {result['config']['repeats']} moves"),
        ("held_bias_um", "held-out bias"),
        ("dense_um", "dense grid"),
        ("dense_bias_um", "dense bias"),
    )
    fig = Figure(figsize=(8.0, 4.4))
    ax = fig.add_subplot()
    x = np.arange(len(keys))
    w = 0.8 / len(bars)
    for i, (key, label) in enumerate(bars):
        mu = [st[k][key][0] for k in keys]
        sd = [st[k][key][1] for k in keys]
        ax.bar(x + (i - 1.5) * w, mu, w, yerr=sd, capsize=2, label=label, hatch="//" if "bias" in key else None)
    ax.axhline(st[FLOOR]["held_repeats_um"][0], color=FLOOR_COLOUR, ls="--", lw=1, label="fit floor, held-out")
    band = summary[setting]["_target_only"]["um"]
    if np.isfinite(band[0]):
        _band(ax, band[0], band[1], "oracle target-only floor")
    ax.set_xticks(x, [result["labels"].get(k, k) for k in keys], rotation=20, ha="right", fontsize=8)
    ax.set_yscale("log")
    ax.set_ylabel("RMS |δ(x, y)| [µm]")
    ax.set_title(f"{result['config']['preset']} preset, {setting}: true error, mean ± std over runs", fontsize=9)
    ax.grid(True, axis="y", which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    return _save(fig, {"setting": setting, "summary": summary[setting]}, path)


def curve_figure(result: dict, path: Path) -> list[Path]:
    """Held-out (repeated moves) and dense-grid RMS against the budget, floors drawn."""
    from matplotlib.figure import Figure
    from matplotlib.ticker import FixedLocator, NullLocator, ScalarFormatter

    summary = summarise(result)
    budgets = [int(b) for b in summary]
    methods = [k for k in summary[str(budgets[0])] if not k.startswith("_") and k not in ("before", ORACLE)]
    fig = Figure(figsize=(11.0, 4.4))
    data: dict[str, Any] = {"budgets": budgets, "rms_um": {}}
    for j, (key, what) in enumerate(
        (("held_repeats_um", f"held-out P1..P8, {result['config']['repeats']} moves"), ("dense_um", "dense grid"))
    ):
        ax = fig.add_subplot(1, 2, j + 1)
        for k in methods:
            mu = np.array([summary[str(b)][k][key][0] for b in budgets])
            sd = np.array([summary[str(b)][k][key][1] for b in budgets])
            data["rms_um"].setdefault(k, {})[key] = {"mean": mu, "std": sd}
            style = {"color": FLOOR_COLOUR, "ls": "--"} if k == FLOOR else {"color": _colour(k)}
            ax.errorbar(budgets, mu, yerr=sd, marker="o", capsize=3, label=result["labels"].get(k, k), **style)
        band = np.array([summary[str(b)]["_target_only"]["um"] for b in budgets])
        if np.all(np.isfinite(band[:, 0])):
            m, s = float(np.mean(band[:, 0])), float(np.mean(band[:, 1]))
            _band(ax, m, s, "oracle target-only floor (± std)")
            data["target_only_um"] = {"mean": band[:, 0], "std": band[:, 1]}
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.xaxis.set_major_locator(FixedLocator(budgets))
        ax.xaxis.set_major_formatter(ScalarFormatter())
        ax.xaxis.set_minor_locator(NullLocator())
        ax.set_xlabel("measured poses (48: the paper's grid; others: Halton)")
        ax.set_ylabel(f"RMS |δ(x, y)|, {what} [µm]")
        ax.grid(True, which="both", alpha=0.3)
        if j == 0:
            ax.legend(fontsize=7)
    fig.suptitle(
        f"{result['config']['preset']} preset: true error against the budget, mean ± std over runs", fontsize=9
    )
    return _save(fig, data, path)


def coverage_data(result: dict) -> dict[str, dict]:
    """Per method with a sigma: pooled dense-grid errors and sigmas over the runs of the first
    setting, (N, 3) each [mm, mm, rad], and the coverage of the pooled set."""
    from fourrrr.evaluation.floor import coverage

    setting = result["config"]["settings"][0]
    out: dict[str, dict] = {}
    for run in (r for r in result["runs"] if r["setting"] == setting):
        for k, rec in run["methods"].items():
            if "dense_sigma" not in rec:
                continue
            d = out.setdefault(k, {"errors": [], "sigma": [], "source": rec["sigma_source"]})
            d["errors"].append(np.asarray(rec["dense_errors"], dtype=np.float64))
            d["sigma"].append(np.asarray(rec["dense_sigma"], dtype=np.float64))
    for d in out.values():
        d["errors"], d["sigma"] = np.concatenate(d["errors"]), np.concatenate(d["sigma"])
        d["coverage"] = coverage(d["errors"], d["sigma"])
    return out


def coverage_figure(result: dict, path: Path) -> list[Path]:
    """Coverage vs k and |err| vs sigma_r for every method that predicts a sigma (none: no figure)."""
    from matplotlib.figure import Figure

    cov = coverage_data(result)
    if not cov:
        return []
    fig = Figure(figsize=(11.0, 4.4))
    ax, bx = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    first = next(iter(cov.values()))["coverage"]
    ax.plot(first["k"], first["gauss_axis"], color="k", lw=1, label="Gaussian, per axis")
    ax.plot(first["k"], first["gauss_radial_isotropic"], color="k", lw=1, ls=":", label="Gaussian, radial (isotropic)")
    for k, d in cov.items():
        c, label = d["coverage"], f"{result['labels'].get(k, k)} ({d['source']})"
        axis = (np.asarray(c["x"]) + np.asarray(c["y"])) / 2
        ax.plot(c["k"], axis, marker="o", color=_colour(k), label=f"{label}: per axis")
        ax.plot(c["k"], c["radial"], marker="s", ls="--", color=_colour(k), label=f"{label}: radial")
        e, s = d["errors"], d["sigma"]
        bx.scatter(np.hypot(s[:, 0], s[:, 1]) * UM_PER_MM, np.hypot(e[:, 0], e[:, 1]) * UM_PER_MM, s=6,
                   color=_colour(k), alpha=0.5, label=label)  # fmt: skip
    lim = np.array(bx.get_xlim())
    for kk, ls in ((1, ":"), (2, "--")):
        bx.plot(lim, kk * lim, color="k", ls=ls, lw=1, label=f"|err| = {kk} sigma_r")
    ax.set_xlabel("k")
    ax.set_ylabel("fraction of dense-grid targets with |err| <= k sigma")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    bx.set_xscale("log")
    bx.set_yscale("log")
    bx.set_xlabel("predicted sigma_r = hypot(sigma_x, sigma_y) [µm]")
    bx.set_ylabel("true |δ(x, y)| [µm]")
    bx.grid(True, which="both", alpha=0.3)
    bx.legend(fontsize=7)
    data = {k: {"source": d["source"], "coverage": d["coverage"]} for k, d in cov.items()}
    return _save(fig, data, path)


def write_figures(result: dict, folder: str | Path) -> list[Path]:
    """Every figure the result supports, into ``folder``; returns the paths written."""
    folder = Path(folder)
    if result["config"]["mode"] == "budgets":
        written = curve_figure(result, folder / "accuracy_curve.png")
    else:
        written = methods_figure(result, folder / "accuracy_methods.png")
    return written + coverage_figure(result, folder / "accuracy_coverage.png")
