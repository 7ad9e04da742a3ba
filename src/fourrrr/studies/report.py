"""``fourrrr report`` / ``python -m fourrrr.studies.report``: the paper's tables and figures reproduced, the
new methods beside them, over many robots with error bars.

    fourrrr report --preset paper --robots 10 --out reports/paper

runs (or resumes) the multi-robot study of :mod:`fourrrr.studies.runner` into ``<out>/cache`` and
``<out>/study.json``, then writes ``<out>/report.md`` and its PNG figures. The writer only formats:
every number in ``report.md`` is read from ``study.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from fourrrr.io.files import atomic_write_bytes, save_figure
from fourrrr.studies.runner import REFERENCE, RL_METHOD, StudyConfig, array_from_json, run_study

FIGURES = ("fig13_dx.png", "fig14_dy.png", "fig15_dphi.png", "fig16_heldout.png", "gesi_fig5.png", "gesi_fig6.png",
           "study_rms.png", "learning_curve.png")
DPI = 80
GESI_DPI = 75  # plot_gesi draws 12 in wide: 900 px, readable on GitHub
_COLOURS = {"before": "#7f7f7f", "paper": "#1f77b4", "geometric": "#ff7f0e", "geometric+idw": "#2ca02c",
            "mlp-structured": "#d62728", "mlp-pose": "#9467bd", RL_METHOD: "#8c564b"}


# --- small formatting helpers -------------------------------------------------------------------

def _f(x, nd: int = 2, scale: float = 1.0) -> str:
    return "—" if x is None else f"{x * scale:.{nd}f}"


def _pm(d: dict, nd: int = 1, scale: float = 1.0) -> str:
    """'mean ± std' of a _mean_std dict."""
    if not d or d.get("mean") is None:
        return "—"
    if d.get("std") is None:
        return f"{d['mean'] * scale:.{nd}f}"
    return f"{d['mean'] * scale:.{nd}f} ± {d['std'] * scale:.{nd}f}"


def _p(x) -> str:
    return "—" if x is None else (f"{x:.2g}" if x >= 1e-3 else f"{x:.1e}")


def _label(study: dict, m: str) -> str:
    return study["labels"].get(m, m)


# --- figures ------------------------------------------------------------------------------------

def _save(fig, path: Path) -> Path:
    return save_figure(fig, path, dpi=DPI)


def _figure(**kw):
    # the object-oriented Figure renders PNG on its own: no pyplot, no global backend switch
    from matplotlib.figure import Figure

    return Figure(**kw)


_DOF = {"dx": (0, "δx", "µm", 1e3), "dy": (1, "δy", "µm", 1e3), "dphi": (2, "δφ", "m°", np.degrees(1.0) * 1e3)}


def fig_error_map(study: dict, dof: str, path: Path) -> Path:
    """Figs. 13–15: one DOF's true error over the 160 mm square, before and after every method."""
    import matplotlib

    feat = study["featured"]
    mp = feat["maps"]
    n = mp["n_grid"]
    h = mp["half_width_mm"]
    grid = array_from_json(mp["grid"])
    idx, sym, unit, scale = _DOF[dof]
    methods = [m for m in study["methods_featured"] if m in mp["errors"]]
    ncol = 4
    nrow = int(np.ceil(len(methods) / ncol))
    # constrained layout: the colour bars of the first row would otherwise push titles into ticks
    fig = _figure(figsize=(3.3 * ncol, 3.3 * nrow + 0.6), layout="constrained")
    axes = fig.subplots(nrow, ncol, squeeze=False)
    step = 2 * h / (n - 1)
    ext = (-h - step / 2, h + step / 2, -h - step / 2, h + step / 2)
    vals = {m: array_from_json(mp["errors"][m])[:, idx].reshape(n, n) * scale for m in methods}
    gx, gy = grid[:, 0].reshape(n, n), grid[:, 1].reshape(n, n)
    in120 = (np.abs(gx) <= 60.0 + 1e-9) & (np.abs(gy) <= 60.0 + 1e-9)
    # the shared scale comes from the calibrated square: outside it every model extrapolates, and
    # one method's corners would wash out every other panel
    after = np.concatenate([v[in120 & np.isfinite(v)] for m, v in vals.items() if m != "before"] or [np.zeros(1)])
    v_after = float(np.percentile(np.abs(after), 99)) if after.size else 1.0
    cmap = matplotlib.colormaps["RdBu_r"].copy()
    cmap.set_bad("#bbbbbb")
    cal = array_from_json(mp["calibration_targets"])
    test = array_from_json(study["test_points"])
    for ax, m in zip(axes.flat, methods):
        v = vals[m]
        lim = float(np.nanmax(np.abs(v))) if m == "before" else v_after
        lim = lim if np.isfinite(lim) and lim > 0 else 1.0
        im = ax.imshow(v, origin="lower", extent=ext, cmap=cmap, vmin=-lim, vmax=lim, interpolation="nearest")
        ax.plot(cal[:, 0], cal[:, 1], "k.", ms=2.5)
        ax.plot(test[:, 0], test[:, 1], "x", color="lime", ms=5, mew=1.5)
        ax.plot([-60, 60, 60, -60, -60], [-60, -60, 60, 60, -60], "k--", lw=0.6)
        s = feat["full160"]["stats"].get(m, {})
        rng = ("" if not s.get("n") else
               f"\nrange {_f(s[('dx', 'dy')[idx] + '_range_mm'] if idx < 2 else s['dphi_range_deg'], 1, scale if idx < 2 else 1e3)} {unit}")
        ax.set_title(_label(study, m) + rng, fontsize=8)
        ax.tick_params(labelsize=7)
        if m == "before" or m == methods[1]:
            fig.colorbar(im, ax=ax, shrink=0.8).ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(methods):]:
        ax.axis("off")
    fig.suptitle(f"{sym} [{unit}], true error over the 160 mm square ({study['config']['backend']} backend, robot "
                 f"{feat['robot']})\ndots: the 48 calibration poses, ×: P1..P8, dashed: the 120 mm square; "
                 f"after-panels share one colour scale (99th percentile of |{sym}| inside the 120 mm square), "
                 f"grey: not commandable", fontsize=8)
    return _save(fig, path)


def fig_heldout(study: dict, path: Path) -> Path:
    """Fig. 16: errors at the 8 held-out points, every method (MLP bars with the ensemble's σ)."""
    feat = study["featured"]["held_out"]
    methods = [m for m in study["methods_featured"] if m in feat["errors"]]
    fig = _figure(figsize=(11, 7.5))
    axes = fig.subplots(3, 1, sharex=True)
    x = np.arange(8)
    w = 0.8 / len(methods)
    for i, (ax, dof) in enumerate(zip(axes, ("dx", "dy", "dphi"))):
        _, sym, unit, scale = _DOF[dof]
        for j, m in enumerate(methods):
            e = array_from_json(feat["errors"][m])[:, i] * scale
            unc = feat.get("uncertainty", {}).get(m)
            yerr = None if unc is None else array_from_json(unc)[:, i] * scale
            ax.bar(x + (j - (len(methods) - 1) / 2) * w, e, w, yerr=yerr, capsize=2, color=_COLOURS.get(m),
                   label=_label(study, m), error_kw={"lw": 0.8})
        ax.axhline(0, color="k", lw=0.6)
        ax.set_ylabel(f"{sym} [{unit}]")
        ax.grid(axis="y", alpha=0.3)
    axes[-1].set_xticks(x)
    axes[-1].set_xticklabels([f"P{k + 1}\n({p[0]:g}, {p[1]:g})" for k, p in enumerate(study["test_points"])],
                             fontsize=8)
    axes[0].legend(fontsize=7, ncol=4, loc="upper left")
    fig.suptitle(f"Fig. 16: true errors at the held-out points, robot {study['featured']['robot']} "
                 f"({study['config']['backend']}); MLP error bars: ensemble predictive σ", fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    return _save(fig, path)


def fig_study_rms(study: dict, path: Path) -> Path:
    """Held-out RMS |δxy| per method over the drawn robots: mean ± std bars and each robot."""
    methods = study["methods"]
    summ = study["summary"]["pos_rms_mm"]
    fig = _figure(figsize=(9, 4.8))
    ax1, ax2 = fig.subplots(1, 2, gridspec_kw={"width_ratios": [3, 2]})
    x = np.arange(len(methods))
    for j, m in enumerate(methods):
        s = summ[m]
        if s["mean"] is None:
            continue
        ax1.bar(j, s["mean"] * 1e3, yerr=(s["std"] or 0) * 1e3, capsize=4, color=_COLOURS.get(m), alpha=0.8)
        pts = [r["stats"][m]["pos_rms_mm"] * 1e3 if m != RL_METHOD else (r["rl_stats"] or {}).get("pos_rms_mm")
               for r in study["robots"]]
        pts = [p for p in pts if p is not None]
        ax1.plot(np.full(len(pts), j) + np.linspace(-0.2, 0.2, len(pts)), pts, "k.", ms=4)
    ax1.set_xticks(x)
    ax1.set_xticklabels([_label(study, m).replace(": ", ":\n") for m in methods], fontsize=7, rotation=30,
                        ha="right", rotation_mode="anchor")
    ax1.set_yscale("log")
    ax1.set_ylabel("held-out RMS |δ(x, y)| on P1..P8 [µm]")
    ax1.grid(axis="y", which="both", alpha=0.3)
    ax1.set_title(f"{len(study['robots'])} robots: mean ± std, dots: each robot", fontsize=9)
    pr = study["paired_pos_rms"]
    others = [m for m in methods if m != REFERENCE and pr.get(m, {}).get("n")]
    for j, m in enumerate(others):
        d = pr[m]
        ax2.barh(j, d["diff_mean"] * 1e3, xerr=(d["diff_std"] or 0) * 1e3, capsize=3, color=_COLOURS.get(m))
    ax2.axvline(0, color="k", lw=0.6)
    ax2.set_yticks(np.arange(len(others)))
    ax2.set_yticklabels([_label(study, m) for m in others], fontsize=7)
    ax2.set_xlabel(f"RMS minus {_label(study, REFERENCE)} [µm] (paired)", fontsize=8)
    ax2.grid(axis="x", alpha=0.3)
    ax2.set_title("paired difference, mean ± std", fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def fig_learning_curve(study: dict, path: Path) -> Path:
    lc = study["learning_curve"]
    fig = _figure(figsize=(6.4, 4.4))
    ax = fig.subplots()
    for m, rows in lc["summary"].items():
        mu = [r["mean"] for r in rows]
        sd = [r["std"] or 0.0 for r in rows]
        ax.errorbar(lc["budgets"], mu, yerr=sd, marker="o", capsize=3, label=_label(study, m), color=_COLOURS.get(m))
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xticks(lc["budgets"])
    ax.set_xticklabels([str(b) for b in lc["budgets"]])
    ax.set_xlabel("measured poses (48: the paper's grid; others: Halton)")
    ax.set_ylabel("RMS |δ(x, y)| on P1..P8 [µm]")
    ax.set_title(f"learning curve, robots 0..{study['config']['curve_seeds'] - 1}, mean ± std", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def fig_gesi(study: dict, key: str, path: Path) -> Path:
    """Figs. 5–6 through ``sensitivity.plot_gesi`` from the saved GESI values, 900 px wide."""
    from fourrrr.model.geometry import PARAM_NAMES
    from fourrrr.calibration.sensitivity import GesiResult, plot_gesi

    g = study["gesi"][key]
    res = GesiResult(values=np.asarray(g["values"]), names=PARAM_NAMES, angle_error_rad=np.radians(g["angle_error_deg"]),
                     length_error_mm=g["length_error_mm"], n_grid=g["n_grid"], half_width_mm=g["half_width_mm"],
                     weighted=g["weighted"])
    fig_no = key[-1]
    plot_gesi(res, path, title=f"Fig. {fig_no}: 4RRR GESI (angle errors {g['angle_error_deg']:g}°, length errors "
                               f"{g['length_error_mm']:g} mm, paper's Je)", dpi=GESI_DPI)
    return path


# --- the Markdown ---------------------------------------------------------------------------------

def _table_v_rows(study: dict, block: dict, methods: list[str]) -> list[str]:
    rows = ["| method | δx (mm) | δy (mm) | max \\|δφ\\| (°) | RMS \\|δxy\\| (µm) | max \\|δxy\\| (µm) | "
            "reduction δx / δy / δφ (%) |", "|---|---|---|---|---|---|---|"]
    for m in methods:
        s = block["stats"].get(m)
        if not s or not s.get("n"):
            rows.append(f"| {_label(study, m)} | — | — | — | — | — | not evaluated |")
            continue
        red = block["reduction_pct"].get(m)
        red_s = "—" if red is None else f"{red['dx']:.1f} / {red['dy']:.1f} / {red['dphi']:.1f}"
        fail = f" ({s['n_failed']} of {s['n'] + s['n_failed']} points not commandable)" if s.get("n_failed") else ""
        rows.append(f"| {_label(study, m)}{fail} | {s['dx_min_mm']:.4f} ~ {s['dx_max_mm']:.4f} | "
                    f"{s['dy_min_mm']:.4f} ~ {s['dy_max_mm']:.4f} | {s['dphi_abs_max_deg']:.4f} | "
                    f"{s['pos_rms_mm'] * 1e3:.2f} | {s['pos_max_mm'] * 1e3:.2f} | {red_s} |")
    ref = study["paper_reference"]["table_v"]
    b, a, r = ref["before"], ref["after"], ref["reduction_pct"]
    rows.append(f"| *paper's robot, before (Table V)* | {b['dx_mm'][0]:.2f} ~ {b['dx_mm'][1]:.2f} | "
                f"{b['dy_mm'][0]:.2f} ~ {b['dy_mm'][1]:.2f} | {b['dphi_abs_max_deg']:.2f} | — | — | — |")
    rows.append(f"| *paper's robot, after its method (Table V)* | {a['dx_mm'][0]:.2f} ~ {a['dx_mm'][1]:.2f} | "
                f"{a['dy_mm'][0]:.2f} ~ {a['dy_mm'][1]:.2f} | {a['dphi_abs_max_deg']:.2f} | — | — | "
                f"{r['dx']:.1f} / {r['dy']:.1f} / {r['dphi']:.1f} |")
    return rows


def _repro(study: dict, robot_seed, seed: int) -> str:
    cfg = study["config"]
    args = []
    if robot_seed is not None:
        args += ["--robot-seed", str(robot_seed)]
    if seed != 0:
        args += ["--seed", str(seed)]
    if cfg["backend"] != "pymunk":
        args += ["--backend", cfg["backend"]]
    if cfg["plan"] != "paper48":
        args += ["--plan", cfg["plan"]]
    from fourrrr.compensation.residual_mlp import DEFAULTS, HYPERPARAMETERS

    for k, d in ((k, getattr(DEFAULTS, k)) for k in HYPERPARAMETERS):
        if cfg[k] != d:
            args += [f"--{k.replace('_', '-')}", f"{cfg[k]:g}"]
    return "python training/train_residual.py " + " ".join(args + ["--out", "/tmp/model.json"])


def markdown(study: dict, figures: dict[str, str]) -> str:
    cfg = study["config"]
    feat = study["featured"]
    tim = study["timing"]
    methods = study["methods"]
    fm = study["methods_featured"]
    nrob = len(study["robots"])
    L = []
    add = L.append
    add(f"# 4RRR calibration report: preset \"{cfg['preset']}\"")
    add("")
    add(f"Yao et al. (2017), *Error modeling and calibration of a 4RRR redundant positioning system*: the paper's "
        f"tables and figures reproduced on the simulated robot, with the new methods beside the paper's. Generated "
        f"by `fourrrr report --preset {cfg['preset']} --robots {cfg['robots']}{' --quick' if cfg['quick'] else ''}` "
        f"(fourrrr {study['code_version']}); every number below is read from [`study.json`](study.json).")
    add("")
    add(f"- **Featured robot**: the embedded `{cfg['preset']}` robot (noise seed {feat['seed']}), {cfg['backend']} "
        f"backend, plan `{cfg['plan']}` (48 poses, φ = 0), evaluated on the eight held-out points P1..P8 with the "
        f"simulator's true pose. Same numbers as `{_repro(study, None, feat['seed'])}` prints.")
    add(f"- **Multi-robot study**: {nrob} robots drawn from the preset (`robot_seed` k = 0..{nrob - 1}, noise seed k); "
        f"robot k reproduces with `{_repro(study, 'k', 1).replace('--seed 1', '--seed k')}`.")
    add(f"- Training: {cfg['epochs']} epochs, ensemble {cfg['ensemble']}, {cfg['hidden']} hidden units, "
        f"{cfg['harmonics']} harmonics{' (**quick mode**: tiny budgets, numbers not representative)' if cfg['quick'] else ''}.")
    add(f"- Wall time of this run: **{tim['wall_s']:.0f} s** on {tim['workers']} worker process(es) "
        f"({tim['cpu_count']} CPU cores), {tim['jobs_run']} jobs computed, {tim['jobs_cached']} from the cache.")
    add("")
    add("## Headline: held-out accuracy over robots")
    add("")
    add(f"True RMS position error |δ(x, y)| on P1..P8, mean ± std over the {nrob} drawn robots; the paired columns "
        f"compare each method with the paper's method robot by robot (difference of RMS, robots where the method is "
        f"better, two-sided paired t-test and Wilcoxon signed-rank p-values).")
    add("")
    add("| method | RMS \\|δxy\\| (µm) | max \\|δxy\\| (µm) | max \\|δφ\\| (m°) | Δ vs paper (µm) | "
        "better than paper | t-test p | Wilcoxon p |")
    add("|---|---|---|---|---|---|---|---|")
    sm = study["summary"]
    pr = study["paired_pos_rms"]
    for m in methods:
        d = pr.get(m, {})
        wins = "—" if m == REFERENCE or not d.get("n") else f"{d['wins']} / {d['n']}"
        dm = "—" if m == REFERENCE else _pm({"mean": d.get("diff_mean"), "std": d.get("diff_std")}, 1, 1e3)
        add(f"| {_label(study, m)} | {_pm(sm['pos_rms_mm'][m], 1, 1e3)} | {_pm(sm['pos_max_mm'][m], 1, 1e3)} | "
            f"{_pm(sm['dphi_abs_max_deg'][m], 1, 1e3)} | {dm} | {wins} | "
            f"{'—' if m == REFERENCE else _p(d.get('t_p'))} | {'—' if m == REFERENCE else _p(d.get('wilcoxon_p'))} |")
    if RL_METHOD not in methods:
        add(f"| {_label(study, RL_METHOD)} | — | — | — | — | — | — | — |")
    add("")
    add(_rl_note(study))
    add("")
    add(f"![held-out RMS over robots]({figures['study_rms.png']})")
    add("")
    add("## Table V: before and after calibration, every method")
    add("")
    add(f"Featured robot ({feat['robot']}), **held-out points P1..P8**, true errors. The last two rows are the "
        f"paper's own Table V (its real robot, errors over its measured points); reduction = 1 − range after / range "
        f"before per DOF (max |δφ| for φ), as the paper computes it.")
    add("")
    L.extend(_table_v_rows(study, feat["held_out"], fm))
    add("")
    add(f"Same robot on the dense {cfg['map_grid']} × {cfg['map_grid']} grid, restricted to the **120 mm square** "
        f"the calibration poses cover (SPEC §5 compares \"after\" there):")
    add("")
    L.extend(_table_v_rows(study, feat["dense120"], fm))
    add("")
    add("And over the whole **160 mm square** (outside the 120 mm square every model extrapolates):")
    add("")
    L.extend(_table_v_rows(study, feat["full160"], fm))
    add("")
    add(f"Consistency: the error maps come from a refit of the same campaign; its held-out errors differ from "
        f"`run_story`'s by at most {feat['refit_max_diff_mm'] * 1e3:.3g} µm.")
    add("")
    add("## Figs. 13–15: error maps before and after")
    add("")
    add(f"True errors (simulator, {cfg['backend']} backend) on a {cfg['map_grid']} × {cfg['map_grid']} grid over the "
        f"160 mm square, φ = 0, returning home between poses; black dots: the 48 calibration poses; green ×: the "
        f"held-out points; dashed: the 120 mm square. \"Before\" has its own colour scale, the methods share one.")
    add("")
    for f, cap in (("fig13_dx.png", "Fig. 13: δx"), ("fig14_dy.png", "Fig. 14: δy"), ("fig15_dphi.png", "Fig. 15: δφ")):
        add(f"![{cap}]({figures[f]})")
        add("")
    add("## Fig. 16: the eight held-out points")
    add("")
    add(f"![Fig. 16]({figures['fig16_heldout.png']})")
    add("")
    add("## Table III: repeatability (ISO 9283)")
    add("")
    iso = feat["iso9283"]
    isum = study["iso_summary"]
    ref3 = study["paper_reference"]["table_iii"]
    add(f"{iso['cycles']} cycles P6 → P1, 1 mm apart, Keyence-like sensor (0.025 µm); RP = l̄ ± 3S [mm].")
    add("")
    add(f"| test point | featured robot | {nrob} drawn robots: l̄ (mean ± std) | 3S (mean ± std) | paper (Table III) |")
    add("|---|---|---|---|---|")
    for j, name in enumerate(iso["names"]):
        pp = ref3.get(name)
        add(f"| {name} | {iso['l_bar_mm'][j]:.4f} ± {iso['three_s_mm'][j]:.4f} | {_pm(isum['l_bar_mm'][j], 4)} | "
            f"{_pm(isum['three_s_mm'][j], 4)} | {'—' if pp is None else f'{pp[0]:.4f} ± {pp[1]:.4f}'} |")
    add("")
    add("## Table IV: identified parameters")
    add("")
    L.extend(_table_iv(study))
    add("")
    add("## Figs. 5–6: global error sensitivity (GESI)")
    add("")
    for key in ("fig5", "fig6"):
        g = study["gesi"][key]
        add(f"Angle errors {g['angle_error_deg']:g}°, length errors {g['length_error_mm']:g} mm, "
            f"{g['n_grid']} × {g['n_grid']} grid over the 160 mm square, the paper's Je:")
        add("")
        add("| DOF | share of the four δα | dominant chains | top sources |")
        add("|---|---|---|---|")
        for i, dof in enumerate(("δx", "δy", "δφ")):
            top = ", ".join(f"{n} {v:.3f}" for n, v in g["top_sources"][i])
            add(f"| {dof} | {g['dalpha_share'][i]:.3f} | {', '.join(map(str, g['dominant_chains'][i]))} | {top} |")
        add("")
        add(f"![GESI {key}]({figures[f'gesi_{key}.png']})")
        add("")
    add("## Learning curve")
    add("")
    lc = study["learning_curve"]
    add(f"Held-out RMS |δxy| [µm] against the measurement budget (48: the paper's grid; others: scrambled Halton "
        f"poses over the 120 mm square), robots 0..{cfg['curve_seeds'] - 1}, mean ± std "
        f"(`pipeline.learning_curve`).")
    add("")
    add("| method | " + " | ".join(f"{b} poses" for b in lc["budgets"]) + " |")
    add("|---|" + "---|" * len(lc["budgets"]))
    for m, rows in lc["summary"].items():
        add(f"| {_label(study, m)} | " + " | ".join(_pm(r, 1) for r in rows) + " |")
    add("")
    add(f"![learning curve]({figures['learning_curve.png']})")
    add("")
    add("## How this was computed")
    add("")
    add("- Per robot, `fourrrr.studies.story.run_story` (what `training/train_residual.py` runs): the 48-pose laser-tracker "
        "campaign, the paper's calibration (linear identification at φ = 0 + IDW), ours (noise-weighted, "
        "servo-compliant, iterated; with and without IDW), the residual MLPs (structured joint-space and pose-space), "
        "evaluation on P1..P8 with the same servo-noise stream for every method.")
    add("- Repeatability: `fourrrr.evaluation.repeatability.iso9283`; identification: `fourrrr.calibration.identification.identify`; GESI: "
        "`fourrrr.calibration.sensitivity.gesi`; learning curve: `fourrrr.studies.story.learning_curve`.")
    add("- Study cache: `cache/` beside this file, one JSON per job, keyed by the study configuration and code "
        "version; rerunning the command resumes and only computes what is missing.")
    return "\n".join(L) + "\n"


def _rl_note(study: dict) -> str:
    rl = study["rl"]
    if not rl["policies"]:
        return (f"**{_label(study, RL_METHOD)}: not trained** — no `models/*.json` of kind `rl-policy` was found; RL "
                f"training takes minutes per robot, so it is not part of the per-robot study.")
    parts = []
    for name, r in rl["results"].items():
        rob = "the embedded robot" if r["robot_seed"] is None else f"robot #{r['robot_seed']}"
        if r.get("error"):
            parts.append(f"`{r['policy']}` on {rob}: evaluation failed ({r['error']})")
        else:
            parts.append(f"`{r['policy']}` on {rob}: RMS |δxy| {r['stats']['pos_rms_mm'] * 1e3:.2f} µm")
    return (f"**{_label(study, RL_METHOD)}**: trained per robot (minutes each), so only where a policy exists: "
            + "; ".join(parts) + ". Robots without a policy show —.")


def _table_iv(study: dict) -> list[str]:
    feat = study["featured"]
    ids = feat["identification"]
    names = study["param_names"]
    true = feat["true_errors"]
    ref = study["paper_reference"]["table_iv"]
    rows = []
    for key, what in (("paper", "paper's method (one unweighted solve about the nominal model)"),
                      ("ours", "ours (noise-weighted, servo-compliant, iterated, truncated SVD)")):
        d = ids[key]
        rows.append(f"- {what}: rank {d['rank']} of {len(names)}, condition number {d['condition_number']:.3g}, "
                    f"residual RMS δx {d['residual_rms'][0] * 1e3:.2f} µm, δy {d['residual_rms'][1] * 1e3:.2f} µm, "
                    f"δφ {np.degrees(d['residual_rms'][2]) * 1e3:.3f} m°.")
    rows.append(f"- Not identifiable at φ = 0 ({len(ids['ours']['null_combinations'])} directions, minimum-norm "
                f"solution taken): " + "; ".join(f"`{c}`" for c in ids["ours"]["null_combinations"]) + ".")
    rows.append("")
    rows.append("Identified value ± σ (σ from the tracker noise) [mrad, µm]; *true*: the simulated robot's error; "
                "identifiable: the parameter's axis has no component in the null space of the plan; last column: "
                "the paper's Table IV as printed (its units and row labels).")
    rows.append("")
    rows.append("| parameter | true | paper's method ± σ | ours ± σ | identifiable | paper's Table IV |")
    rows.append("|---|---|---|---|---|---|")
    for i, n in enumerate(names):
        kind, chain = n.rsplit("_", 1)
        unit = "mrad" if kind in ("dalpha", "dbeta") else "µm"
        pv = ref.get(kind)
        pv_s = "—" if pv is None else f"{pv[1][int(chain) - 1]:.4f} {pv[0]}"
        cells = []
        for key in ("paper", "ours"):
            d = ids[key]
            std = d["std"][i]
            cells.append(f"{d['errors'][i] * 1e3:.2f} ± {'—' if std is None else f'{std * 1e3:.2f}'}")
        ok = ids["ours"]["identifiable"][i]
        rows.append(f"| {n} ({unit}) | {true[i] * 1e3:.2f} | {cells[0]} | {cells[1]} | {'yes' if ok else 'no'} | "
                    f"{pv_s} |")
    return rows


def write_report(out_dir: str | os.PathLike) -> Path:
    """Write ``report.md`` and the figures from ``<out>/study.json``; returns the report path."""

    out = Path(out_dir)
    study = json.loads((out / "study.json").read_text())
    fm = [m for m in study["featured"]["held_out"]["stats"]]
    study["methods_featured"] = fm
    figs = {f: f for f in FIGURES}
    fig_error_map(study, "dx", out / "fig13_dx.png")
    fig_error_map(study, "dy", out / "fig14_dy.png")
    fig_error_map(study, "dphi", out / "fig15_dphi.png")
    fig_heldout(study, out / "fig16_heldout.png")
    fig_gesi(study, "fig5", out / "gesi_fig5.png")
    fig_gesi(study, "fig6", out / "gesi_fig6.png")
    fig_study_rms(study, out / "study_rms.png")
    fig_learning_curve(study, out / "learning_curve.png")
    path = out / "report.md"
    atomic_write_bytes(path, markdown(study, figs).encode())
    return path


# --- command line -------------------------------------------------------------------------------

def add_arguments(p: argparse.ArgumentParser) -> None:
    from fourrrr.cli import counting_int
    from fourrrr.robots.presets import PRESETS

    p.add_argument("--preset", default="paper", choices=PRESETS, help="robot preset (default: paper)")
    p.add_argument("--robots", type=counting_int(1, 10_000), default=None,
                   help="drawn robots of the preset in the multi-robot study (default 3; --quick: 1)")
    p.add_argument("--out", default=None, help="report folder (default: reports/<preset>, --quick: reports/<preset>-quick)")
    p.add_argument("--backend", default="pymunk", choices=("pymunk", "analytic"),
                   help="simulator for every robot (default pymunk; analytic agrees to ~µm)")
    p.add_argument("--quick", action="store_true",
                   help="tiny budgets for tests: 60 epochs, ensemble 2, 9x9 maps, 2 learning-curve budgets")
    p.add_argument("--workers", type=counting_int(1, 1024), default=None, help="worker processes (default: all CPU cores)")
    p.add_argument("--models-dir", default="models", help="where to look for trained RL policies (default models/)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def run(args: argparse.Namespace) -> int:
    from fourrrr.io.files import check_output_folder

    robots = args.robots if args.robots is not None else (1 if args.quick else 3)
    kw = dict(preset=args.preset, robots=robots, backend=args.backend, models_dir=args.models_dir)
    cfg = StudyConfig.quick_config(**kw) if args.quick else StudyConfig(**kw)
    out = check_output_folder(args.out or f"reports/{args.preset}{'-quick' if args.quick else ''}", "report folder")
    t0 = time.perf_counter()
    run_study(cfg, out, workers=args.workers, progress=not args.no_progress)
    path = write_report(out)
    print(f"wrote {path} and {len(FIGURES)} figures in {time.perf_counter() - t0:.1f} s")
    return 0


def main(argv: list[str] | None = None) -> int:
    from fourrrr.cli import OneLineParser, run_reporting_errors

    p = OneLineParser(prog="python -m fourrrr.studies.report", description=__doc__.split("\n\n")[0])
    add_arguments(p)
    return run_reporting_errors("python -m fourrrr.studies.report", run, p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
