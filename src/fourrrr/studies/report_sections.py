"""The Markdown of ``report.md``, section by section, from ``study.json`` (and the figures' file
names): every number is read from the study, none computed here."""

from __future__ import annotations

from collections.abc import Callable

from fourrrr.compensation.registry import REFERENCE
from fourrrr.console import plural
from fourrrr.rl.plugin import RL_METHOD
from fourrrr.robots import PAPER_PRESET
from fourrrr.studies.config import QUICK_RL_STEPS, RL_STEPS
from fourrrr.studies.figures import mean_std_text, method_label, p_text
from fourrrr.studies.report_tables import section_table_iii, section_table_iv

__all__ = ["markdown"]


def markdown(study: dict, figures: dict[str, str]) -> str:
    """``report.md``: its sections in order (``figures``: each figure's file name, by its name)."""
    lines: list[str] = []
    for title, section in SECTIONS:
        lines += [] if title is None else [f"## {title}", ""]
        lines += section(study, figures)
    return "\n".join(lines) + "\n"


def _table_v_rows(study: dict, block: dict, methods: list[str]) -> list[str]:
    rows = [
        "| method | δx (mm) | δy (mm) | max \\|δφ\\| (°) | RMS \\|δxy\\| (µm) | max \\|δxy\\| (µm) | "
        "reduction δx / δy / δφ (%) |",
        "|---|---|---|---|---|---|---|",
    ]
    for m in methods:
        s = block["stats"].get(m)
        if not s or not s.get("n"):
            rows.append(f"| {method_label(study, m)} | — | — | — | — | — | not evaluated |")
            continue
        red = block["reduction_pct"].get(m)
        red_s = "—" if red is None else f"{red['dx']:.1f} / {red['dy']:.1f} / {red['dphi']:.1f}"
        fail = f" ({s['n_failed']} of {s['n'] + s['n_failed']} points not commandable)" if s.get("n_failed") else ""
        rows.append(
            f"| {method_label(study, m)}{fail} | {s['dx_min_mm']:.4f} ~ {s['dx_max_mm']:.4f} | "
            f"{s['dy_min_mm']:.4f} ~ {s['dy_max_mm']:.4f} | {s['dphi_abs_max_deg']:.4f} | "
            f"{s['pos_rms_mm'] * 1e3:.2f} | {s['pos_max_mm'] * 1e3:.2f} | {red_s} |"
        )
    ref = study["paper_reference"]["table_v"]
    b, a, r = ref["before"], ref["after"], ref["reduction_pct"]
    rows.append(
        f"| *paper's robot, before (Table V)* | {b['dx_mm'][0]:.2f} ~ {b['dx_mm'][1]:.2f} | "
        f"{b['dy_mm'][0]:.2f} ~ {b['dy_mm'][1]:.2f} | {b['dphi_abs_max_deg']:.2f} | — | — | — |"
    )
    rows.append(
        f"| *paper's robot, after its method (Table V)* | {a['dx_mm'][0]:.2f} ~ {a['dx_mm'][1]:.2f} | "
        f"{a['dy_mm'][0]:.2f} ~ {a['dy_mm'][1]:.2f} | {a['dphi_abs_max_deg']:.2f} | — | — | "
        f"{r['dx']:.1f} / {r['dy']:.1f} / {r['dphi']:.1f} |"
    )
    return rows


def _engine_text(timing: dict) -> str:
    """Where the jobs ran, for the wall-time line ("" for the local process pool)."""
    engine = timing.get("engine", "local")
    if engine == "local":
        return ""
    if timing.get("address"):
        return f"of the Dask cluster at {timing['address']} "
    return "of a Dask LocalCluster on this machine "


def _robot_arg(study: dict) -> list[str]:
    """The ``--robot`` (and a lab's ``--instrument``, ``--setup-seed``) arguments that name the study's robot."""
    cfg = study["config"]
    robot = cfg.get("robot", "paper-4rrr")
    out = [] if robot == "paper-4rrr" else ["--robot", str(robot)]
    if cfg.get("instrument") is not None:
        out += ["--instrument", str(cfg["instrument"]), "--setup-seed", str(cfg["setup_seed"])]
    return out


def _repro(study: dict, robot_seed, seed: int) -> str:
    cfg = study["config"]
    args = _robot_arg(study)
    if cfg["preset"] != PAPER_PRESET:  # train_residual.py's default is the paper preset
        args += ["--preset", str(cfg["preset"])]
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
        if isinstance(d, bool) and cfg.get(k, d) != d:
            args += [f"--{'' if cfg[k] else 'no-'}{k.replace('_', '-')}"]
        elif not isinstance(d, bool) and cfg[k] != d:
            args += [f"--{k.replace('_', '-')}", f"{cfg[k]:g}"]
    return "python training/train_residual.py " + " ".join(args + ["--out", "/tmp/model.json"])


def _section_header(study: dict, figures: dict[str, str]) -> list[str]:
    """The title, what generated it, the featured robot and the study's settings."""
    cfg = study["config"]
    feat = study["featured"]
    tim = study["timing"]
    nrob = len(study["robots"])
    L: list[str] = []
    add = L.append
    robot = study.get("robot", {"name": "paper-4rrr", "chains": [None] * 4})
    n_chains = len(robot["chains"])
    paper_robot = cfg.get("robot", "paper-4rrr") == "paper-4rrr"
    kind = "4RRR" if paper_robot else f"{robot['name']} ({n_chains} chains)"
    add(f'# {kind} calibration report: preset "{cfg["preset"]}"')
    add("")
    rl_args = []
    if cfg.get("rl"):
        rl_args = ["--rl"] + (
            [] if cfg["rl_steps"] in (RL_STEPS, QUICK_RL_STEPS) else [f"--rl-steps {cfg['rl_steps']}"]
        )
    cmd = " ".join(
        ["fourrrr report", *_robot_arg(study), f"--preset {cfg['preset']} --robots {cfg['robots']}", *rl_args]
    )
    add(
        f"Yao et al. (2017), *Error modeling and calibration of a 4RRR redundant positioning system*: the paper's "
        f"tables and figures reproduced on the simulated robot, with the new methods beside the paper's. Generated "
        f"by `{cmd}{' --quick' if cfg['quick'] else ''}` "
        f"(fourrrr {study['code_version']}); every number below is read from [`study.json`](study.json)."
    )
    if not paper_robot:
        add("")
        add(
            f"**Robot**: `{robot['name']}`, {n_chains} RRR chains ({7 * n_chains} geometric error parameters), "
            f"described by `{cfg['robot']}`; the paper's method and ours are applied to it unchanged. The rows "
            f"marked *paper's robot* are the paper's own 4RRR, for scale only."
        )
    if cfg.get("instrument") is not None:
        add("")
        add(
            f"**Instrument**: every campaign is read by instrument `{cfg['instrument']}` (SPEC §12; sha256 "
            f"{str(cfg['instrument_sha256'])[:16]}) in its own frame, standing in a simulated setup (the featured "
            f"robot's from setup seed {cfg['setup_seed']}, robot k's from [{cfg['setup_seed']}, k]: metres away at "
            "any angle, its points mm off their mounts); every method runs on the poses its frame and mounts were "
            "registered to, and every error is the tool point's (its point 1) in its frame, at targets given "
            "there. ISO 9283 still reads the Keyence sensor."
        )
    add("")
    add(
        f"- **Featured robot**: the embedded `{cfg['preset']}` robot (noise seed {feat['seed']}), {cfg['backend']} "
        f"backend, plan `{cfg['plan']}` (48 poses, φ = 0), evaluated on the eight held-out points P1..P8 with the "
        f"simulator's true pose. Same numbers as `{_repro(study, None, feat['seed'])}` prints."
    )
    add(
        f"- **Multi-robot study**: {plural(nrob, 'robot')} drawn from the preset (`robot_seed` k = 0..{nrob - 1}, noise seed k); "
        f"robot k reproduces with `{_repro(study, 'k', 1).replace('--seed 1', '--seed k')}`."
    )
    add(
        f"- Training: {cfg['epochs']} epochs, ensemble {cfg['ensemble']}, {cfg['hidden']} hidden units, "
        + (
            "Fourier size, MLP and weight decay chosen per robot by cross-validation"
            if cfg.get("select", False)
            else f"{cfg['harmonics']} harmonics"
        )
        + f"{' (**quick mode**: tiny budgets, numbers not representative)' if cfg['quick'] else ''}."
    )
    add(
        f"- Wall time of this run: **{tim['wall_s']:.0f} s** on {tim['workers']} worker process(es) "
        f"{_engine_text(tim)}({tim['cpu_count']} CPU cores), {tim['jobs_run']} jobs computed, "
        f"{tim['jobs_cached']} from the cache."
    )
    add("")
    return L


def _section_headline(study: dict, figures: dict[str, str]) -> list[str]:
    """Held-out accuracy over the drawn robots, paired against the paper's method."""
    methods = study["methods"]
    nrob = len(study["robots"])
    L: list[str] = []
    add = L.append
    add(
        f"True RMS position error |δ(x, y)| on P1..P8, mean ± std over the {plural(nrob, 'drawn robot')}; the paired columns "
        f"compare each method with the paper's method robot by robot (difference of RMS, robots where the method is "
        f"better, two-sided paired t-test and Wilcoxon signed-rank p-values)."
    )
    add("")
    add(
        "| method | RMS \\|δxy\\| (µm) | max \\|δxy\\| (µm) | max \\|δφ\\| (m°) | Δ vs paper (µm) | "
        "better than paper | t-test p | Wilcoxon p |"
    )
    add("|---|---|---|---|---|---|---|---|")
    sm = study["summary"]
    pr = study["paired_pos_rms"]
    for m in methods:
        d = pr.get(m, {})
        wins = "—" if m == REFERENCE or not d.get("n") else f"{d['wins']} / {d['n']}"
        dm = "—" if m == REFERENCE else mean_std_text({"mean": d.get("diff_mean"), "std": d.get("diff_std")}, 1, 1e3)
        add(
            f"| {method_label(study, m)} | {mean_std_text(sm['pos_rms_mm'][m], 1, 1e3)} | {mean_std_text(sm['pos_max_mm'][m], 1, 1e3)} | "
            f"{mean_std_text(sm['dphi_abs_max_deg'][m], 1, 1e3)} | {dm} | {wins} | "
            f"{'—' if m == REFERENCE else p_text(d.get('t_p'))} | {'—' if m == REFERENCE else p_text(d.get('wilcoxon_p'))} |"
        )
    if RL_METHOD not in methods:
        add(f"| {method_label(study, RL_METHOD)} | — | — | — | — | — | — | — |")
    add("")
    add(_rl_note(study))
    add("")
    add(f"![held-out RMS over robots]({figures['study_rms.png']})")
    add("")
    return L


def _section_table_v(study: dict, figures: dict[str, str]) -> list[str]:
    """The paper's Table V on the featured robot: P1..P8, the 120 mm and the 160 mm square."""
    cfg = study["config"]
    feat = study["featured"]
    fm = study["methods_featured"]
    L: list[str] = []
    add = L.append
    add(
        f"Featured robot ({feat['robot']}), **held-out points P1..P8**, true errors. The last two rows are the "
        f"paper's own Table V (its real robot, errors over its measured points); reduction = 1 − range after / range "
        f"before per DOF (max |δφ| for φ), as the paper computes it."
    )
    add("")
    L.extend(_table_v_rows(study, feat["held_out"], fm))
    add("")
    add(
        f"Same robot on the dense {cfg['map_grid']} × {cfg['map_grid']} grid, restricted to the **120 mm square** "
        f'the calibration poses cover (SPEC §5 compares "after" there):'
    )
    add("")
    L.extend(_table_v_rows(study, feat["dense120"], fm))
    add("")
    add("And over the whole **160 mm square** (outside the 120 mm square every model extrapolates):")
    add("")
    L.extend(_table_v_rows(study, feat["full160"], fm))
    add("")
    add(
        f"Consistency: the error maps come from a refit of the same campaign; its held-out errors differ from "
        f"`run_story`'s by at most {feat['refit_max_diff_mm'] * 1e3:.3g} µm."
    )
    add("")
    return L


def _section_error_maps(study: dict, figures: dict[str, str]) -> list[str]:
    """Figs. 13-15: the featured robot's true-error maps."""
    cfg = study["config"]
    L: list[str] = []
    add = L.append
    add(
        f"True errors (simulator, {cfg['backend']} backend) on a {cfg['map_grid']} × {cfg['map_grid']} grid over the "
        f"160 mm square, φ = 0, returning home between poses; black dots: the 48 calibration poses; green ×: the "
        f'held-out points; dashed: the 120 mm square. "Before" has its own colour scale, the methods share one.'
    )
    add("")
    for f, cap in (("fig13_dx.png", "Fig. 13: δx"), ("fig14_dy.png", "Fig. 14: δy"), ("fig15_dphi.png", "Fig. 15: δφ")):
        add(f"![{cap}]({figures[f]})")
        add("")
    return L


def _section_held_out_points(study: dict, figures: dict[str, str]) -> list[str]:
    """Fig. 16: the eight held-out points."""
    L: list[str] = []
    add = L.append
    add(f"![Fig. 16]({figures['fig16_heldout.png']})")
    add("")
    return L


def _section_gesi(study: dict, figures: dict[str, str]) -> list[str]:
    """Figs. 5-6: the GESI tables and charts."""
    L: list[str] = []
    add = L.append
    for key in ("fig5", "fig6"):
        g = study["gesi"][key]
        add(
            f"Angle errors {g['angle_error_deg']:g}°, length errors {g['length_error_mm']:g} mm, "
            f"{g['n_grid']} × {g['n_grid']} grid over the 160 mm square, the paper's Je:"
        )
        add("")
        add("| DOF | share of the δα_n | dominant chains | top sources |")
        add("|---|---|---|---|")
        for i, dof in enumerate(("δx", "δy", "δφ")):
            top = ", ".join(f"{n} {v:.3f}" for n, v in g["top_sources"][i])
            add(f"| {dof} | {g['dalpha_share'][i]:.3f} | {', '.join(map(str, g['dominant_chains'][i]))} | {top} |")
        add("")
        add(f"![GESI {key}]({figures[f'gesi_{key}.png']})")
        add("")
    return L


def _section_learning_curve(study: dict, figures: dict[str, str]) -> list[str]:
    """The learning curve: held-out error against the measurement budget."""
    cfg = study["config"]
    L: list[str] = []
    add = L.append
    lc = study["learning_curve"]
    add(
        f"Held-out RMS |δxy| [µm] against the measurement budget (48: the paper's grid; others: scrambled Halton "
        f"poses over the 120 mm square), robots 0..{cfg['curve_seeds'] - 1}, mean ± std "
        f"(`fourrrr.studies.learning_curve`)."
    )
    add("")
    add("| method | " + " | ".join(f"{b} poses" for b in lc["budgets"]) + " |")
    add("|---|" + "---|" * len(lc["budgets"]))
    for m, rows in lc["summary"].items():
        add(f"| {method_label(study, m)} | " + " | ".join(mean_std_text(r, 1) for r in rows) + " |")
    add("")
    add(f"![learning curve]({figures['learning_curve.png']})")
    add("")
    return L


def _section_how_computed(study: dict, figures: dict[str, str]) -> list[str]:
    """Which library functions computed what, and the cache."""
    L: list[str] = []
    add = L.append
    add(
        "- Per robot, `fourrrr.studies.story.run_story` (what `training/train_residual.py` runs): the 48-pose laser-tracker "
        "campaign, the paper's calibration (linear identification at φ = 0 + IDW), ours (noise-weighted, "
        "servo-compliant, iterated; with and without IDW), the residual MLPs (structured joint-space and pose-space), "
        "evaluation on P1..P8 with the same servo-noise stream for every method."
    )
    add(
        "- Repeatability: `fourrrr.evaluation.repeatability.iso9283`; identification: `fourrrr.calibration.identification.identify`; GESI: "
        "`fourrrr.calibration.sensitivity.gesi`; learning curve: `fourrrr.studies.learning_curve.learning_curve`."
    )
    add(
        "- Study cache: `cache/` beside this file, one JSON per job, keyed by the study configuration and code "
        "version; rerunning the command resumes and only computes what is missing."
    )
    return L


#: The report's sections in order: (its ``##`` heading, None for the title block; its lines).
SECTIONS: tuple[tuple[str | None, Callable[[dict, dict[str, str]], list[str]]], ...] = (
    (None, _section_header),
    ("Headline: held-out accuracy over robots", _section_headline),
    ("Table V: before and after calibration, every method", _section_table_v),
    ("Figs. 13–15: error maps before and after", _section_error_maps),
    ("Fig. 16: the eight held-out points", _section_held_out_points),
    ("Table III: repeatability (ISO 9283)", section_table_iii),
    ("Table IV: identified parameters", section_table_iv),
    ("Figs. 5–6: global error sensitivity (GESI)", _section_gesi),
    ("Learning curve", _section_learning_curve),
    ("How this was computed", _section_how_computed),
)


def _rl_note(study: dict) -> str:
    rl = study["rl"]
    cfg = study["config"]
    if cfg.get("rl"):
        results = [r for r in rl["results"].values() if r.get("stats")]
        failed = [r for r in rl["results"].values() if r.get("error")]
        return (
            f"**{method_label(study, RL_METHOD)}**: a policy trained in the study for every robot "
            f"(`fourrrr report --rl`, {cfg['rl_steps']:,} env steps = tracker measurements each, on top of that "
            f"robot's structured MLP, seeded by the robot's noise seed), evaluated like every other method"
            + (f"; {len(failed)} failed: " + "; ".join(str(r["error"]) for r in failed) if failed else "")
            + f" ({len(results)} policies)."
        )
    if not rl["policies"]:
        return (
            f"**{method_label(study, RL_METHOD)}: not trained** — no `models/*.json` of kind `rl-policy` trained on "
            f"this robot and preset (`{cfg['preset']}`) was found; `--rl` trains one per robot as jobs of the study."
        )
    parts = []
    for _name, r in rl["results"].items():
        rob = "the embedded robot" if r["robot_seed"] is None else f"robot #{r['robot_seed']}"
        if r.get("error"):
            parts.append(f"`{r['policy']}` on {rob}: evaluation failed ({r['error']})")
        else:
            parts.append(f"`{r['policy']}` on {rob}: RMS |δxy| {r['stats']['pos_rms_mm'] * 1e3:.2f} µm")
    return (
        f"**{method_label(study, RL_METHOD)}**: trained per robot (minutes each), so only where a policy exists: "
        + "; ".join(parts)
        + ". Robots without a policy show —."
    )
