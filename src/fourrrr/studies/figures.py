"""The report's PNG figures (Figs. 5–6, 13–16, the study and the learning curve), drawn from
``study.json`` alone; colours from the method registry."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fourrrr.compensation.registry import BEFORE, METHODS, REFERENCE
from fourrrr.io.files import save_figure
from fourrrr.rl.plugin import RL_METHOD
from fourrrr.studies.cache import array_from_json

FIGURES = (
    "fig13_dx.png",
    "fig14_dy.png",
    "fig15_dphi.png",
    "fig16_heldout.png",
    "gesi_fig5.png",
    "gesi_fig6.png",
    "study_rms.png",
    "learning_curve.png",
)
DPI = 80
GESI_DPI = 75  # plot_gesi draws 12 in wide: 900 px, readable on GitHub


def _colour(m: str) -> str | None:
    return METHODS[m].colour if m in METHODS else None


def number_text(x, nd: int = 2, scale: float = 1.0) -> str:
    return "—" if x is None else f"{x * scale:.{nd}f}"


def mean_std_text(d: dict, nd: int = 1, scale: float = 1.0) -> str:
    """'mean ± std' of a _mean_std dict."""
    if not d or d.get("mean") is None:
        return "—"
    if d.get("std") is None:
        return f"{d['mean'] * scale:.{nd}f}"
    return f"{d['mean'] * scale:.{nd}f} ± {d['std'] * scale:.{nd}f}"


def p_text(x) -> str:
    return "—" if x is None else (f"{x:.2g}" if x >= 1e-3 else f"{x:.1e}")


def method_label(study: dict, m: str) -> str:
    return study["labels"].get(m, m)


def _save(fig, path: Path) -> Path:
    return save_figure(fig, path, dpi=DPI)


def _figure(**kw):
    # the object-oriented Figure renders PNG on its own: no pyplot, no global backend switch
    from matplotlib.figure import Figure

    return Figure(**kw)


_DOF = {"dx": (0, "δx", "µm", 1e3), "dy": (1, "δy", "µm", 1e3), "dphi": (2, "δφ", "m°", np.degrees(1.0) * 1e3)}


def _squares(study: dict) -> tuple[float, float]:
    """(study square, calibration square) half widths of the study's robot [mm] (the paper's: 80, 60)."""
    ws = study.get("robot", {}).get("workspace", {})
    return float(ws.get("half_width_mm", 80.0)), float(ws.get("calibration_half_width_mm", 60.0))


def fig_error_map(study: dict, dof: str, path: Path) -> Path:
    """Figs. 13–15: one DOF's true error over the study square, before and after every method."""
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
    _, c = _squares(study)
    in120 = (np.abs(gx) <= c + 1e-9) & (np.abs(gy) <= c + 1e-9)
    # the shared scale comes from the calibrated square: outside it every model extrapolates, and
    # one method's corners would wash out every other panel
    after = np.concatenate([v[in120 & np.isfinite(v)] for m, v in vals.items() if m != BEFORE] or [np.zeros(1)])
    v_after = float(np.percentile(np.abs(after), 99)) if after.size else 1.0
    cmap = matplotlib.colormaps["RdBu_r"].with_extremes(bad="#bbbbbb")
    cal = array_from_json(mp["calibration_targets"])
    test = array_from_json(study["test_points"])
    for ax, m in zip(axes.flat, methods, strict=False):
        v = vals[m]
        lim = float(np.nanmax(np.abs(v))) if m == BEFORE else v_after
        lim = lim if np.isfinite(lim) and lim > 0 else 1.0
        im = ax.imshow(v, origin="lower", extent=ext, cmap=cmap, vmin=-lim, vmax=lim, interpolation="nearest")
        ax.plot(cal[:, 0], cal[:, 1], "k.", ms=2.5)
        ax.plot(test[:, 0], test[:, 1], "x", color="lime", ms=5, mew=1.5)
        ax.plot([-c, c, c, -c, -c], [-c, -c, c, c, -c], "k--", lw=0.6)
        s = feat["full160"]["stats"].get(m, {})
        rng = (
            ""
            if not s.get("n")
            else f"\nrange {number_text(s[('dx', 'dy')[idx] + '_range_mm'] if idx < 2 else s['dphi_range_deg'], 1, scale if idx < 2 else 1e3)} {unit}"
        )
        ax.set_title(method_label(study, m) + rng, fontsize=8)
        ax.tick_params(labelsize=7)
        if m == BEFORE or m == methods[1]:
            fig.colorbar(im, ax=ax, shrink=0.8).ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(methods) :]:
        ax.axis("off")
    fig.suptitle(
        f"{sym} [{unit}], true error over the {2 * h:g} mm square ({study['config']['backend']} backend, robot "
        f"{feat['robot']})\ndots: the {len(cal)} calibration poses, ×: P1..P8, dashed: the {2 * c:g} mm square; "
        f"after-panels share one colour scale (99th percentile of |{sym}| inside the {2 * c:g} mm square), "
        f"grey: not commandable",
        fontsize=8,
    )
    return _save(fig, path)


def fig_heldout(study: dict, path: Path) -> Path:
    """Fig. 16: errors at the 8 held-out points, every method (MLP bars with the ensemble's σ)."""
    feat = study["featured"]["held_out"]
    methods = [m for m in study["methods_featured"] if m in feat["errors"]]
    fig = _figure(figsize=(11, 7.5))
    axes = fig.subplots(3, 1, sharex=True)
    x = np.arange(8)
    w = 0.8 / len(methods)
    for i, (ax, dof) in enumerate(zip(axes, ("dx", "dy", "dphi"), strict=False)):
        _, sym, unit, scale = _DOF[dof]
        for j, m in enumerate(methods):
            e = array_from_json(feat["errors"][m])[:, i] * scale
            unc = feat.get("uncertainty", {}).get(m)
            yerr = None if unc is None else array_from_json(unc)[:, i] * scale
            ax.bar(
                x + (j - (len(methods) - 1) / 2) * w,
                e,
                w,
                yerr=yerr,
                capsize=2,
                color=_colour(m),
                label=method_label(study, m),
                error_kw={"lw": 0.8},
            )
        ax.axhline(0, color="k", lw=0.6)
        ax.set_ylabel(f"{sym} [{unit}]")
        ax.grid(axis="y", alpha=0.3)
    axes[-1].set_xticks(x)
    axes[-1].set_xticklabels(
        [f"P{k + 1}\n({p[0]:g}, {p[1]:g})" for k, p in enumerate(study["test_points"])], fontsize=8
    )
    axes[0].legend(fontsize=7, ncol=4, loc="upper left")
    fig.suptitle(
        f"Fig. 16: true errors at the held-out points, robot {study['featured']['robot']} "
        f"({study['config']['backend']}); MLP error bars: ensemble predictive σ",
        fontsize=9,
    )
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    return _save(fig, path)


def robot_pos_rms_um(robot: dict, method: str) -> float | None:
    """One robot's held-out RMS |δ(x, y)| of ``method`` [µm] (None: not evaluated on it). The RL
    policy's stats sit apart (``rl_stats``), in mm like every other method's."""
    stats = robot["stats"].get(method) if method != RL_METHOD else robot.get("rl_stats")
    if not stats or stats.get("pos_rms_mm") is None:
        return None
    return float(stats["pos_rms_mm"]) * 1e3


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
        ax1.bar(j, s["mean"] * 1e3, yerr=(s["std"] or 0) * 1e3, capsize=4, color=_colour(m), alpha=0.8)
        pts = [robot_pos_rms_um(r, m) for r in study["robots"]]
        pts = [p for p in pts if p is not None]
        ax1.plot(np.full(len(pts), j) + np.linspace(-0.2, 0.2, len(pts)), pts, "k.", ms=4)
    ax1.set_xticks(x)
    ax1.set_xticklabels(
        [method_label(study, m).replace(": ", ":\n") for m in methods],
        fontsize=7,
        rotation=30,
        ha="right",
        rotation_mode="anchor",
    )
    ax1.set_yscale("log")
    ax1.set_ylabel("held-out RMS |δ(x, y)| on P1..P8 [µm]")
    ax1.grid(axis="y", which="both", alpha=0.3)
    ax1.set_title(f"{len(study['robots'])} robots: mean ± std, dots: each robot", fontsize=9)
    pr = study["paired_pos_rms"]
    others = [m for m in methods if m != REFERENCE and pr.get(m, {}).get("n")]
    for j, m in enumerate(others):
        d = pr[m]
        ax2.barh(j, d["diff_mean"] * 1e3, xerr=(d["diff_std"] or 0) * 1e3, capsize=3, color=_colour(m))
    ax2.axvline(0, color="k", lw=0.6)
    ax2.set_yticks(np.arange(len(others)))
    ax2.set_yticklabels([method_label(study, m) for m in others], fontsize=7)
    ax2.set_xlabel(f"RMS minus {method_label(study, REFERENCE)} [µm] (paired)", fontsize=8)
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
        ax.errorbar(lc["budgets"], mu, yerr=sd, marker="o", capsize=3, label=method_label(study, m), color=_colour(m))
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
    from fourrrr.calibration.sensitivity import GesiResult, plot_gesi

    g = study["gesi"][key]
    res = GesiResult(
        values=np.asarray(g["values"]),
        names=tuple(study["param_names"]),
        angle_error_rad=np.radians(g["angle_error_deg"]),
        length_error_mm=g["length_error_mm"],
        n_grid=g["n_grid"],
        half_width_mm=g["half_width_mm"],
        weighted=g["weighted"],
    )
    fig_no = key[-1]
    plot_gesi(
        res,
        path,
        title=f"Fig. {fig_no}: {study.get('robot', {}).get('name', 'paper-4rrr')} GESI (angle errors {g['angle_error_deg']:g}°, length errors "
        f"{g['length_error_mm']:g} mm, paper's Je)",
        dpi=GESI_DPI,
    )
    return path
