"""The accuracy figures of README.md and docs/, rendered by ``benchmarks/render.py`` from the committed
study summaries (``docs/data/accuracy-*.json``: each is the ``accuracy_summary.json`` that
``python -m fourrrr.studies.accuracy`` writes, copied) and the paper report's ``study.json``.

    python -m fourrrr.studies.accuracy --robots 10 --preset paper-no-backlash --plan paper48 --out runs/a  # -> accuracy-paper48
    python -m fourrrr.studies.accuracy --robots 5 --preset paper-no-backlash --plan paper48 varied-phi optimal48 --out runs/b  # -> plans
    python -m fourrrr.studies.accuracy --robots 5 --preset paper-no-backlash --noise-seeds 0 1 2 3 4 --out runs/c  # -> accuracy-seeds
    python -m fourrrr.studies.accuracy --robots 5 --budgets 48 100 200 400 1600 --preset paper-no-backlash --out runs/f  # -> curve
    python -m fourrrr.studies.accuracy --robots 10 --preset paper --plan paper48 direction-varied --out runs/d
    cp runs/a/accuracy_summary.json docs/data/accuracy-paper48.json   # (b, c, d likewise), then render.py
    python benchmarks/backlash_independent.py 5                        # -> docs/data/backlash-independent.json
    fourrrr report --rl --robots 10 --preset paper --backend analytic -o runs/e
    python benchmarks/render_studies.py --slim runs/e/study.json docs/data/report-paper.json
"""

from __future__ import annotations

import math
from collections.abc import Callable

#: source name -> its file, relative to the repository root
SOURCES = {
    "accuracy-paper48": "docs/data/accuracy-paper48.json",
    "accuracy-plans": "docs/data/accuracy-plans.json",
    "accuracy-seeds": "docs/data/accuracy-seeds.json",
    "accuracy-curve": "docs/data/accuracy-curve.json",
    "accuracy-backlash": "docs/data/accuracy-backlash.json",
    "backlash-independent": "docs/data/backlash-independent.json",
    "report-no-backlash": "reports/paper-no-backlash/study.json",
    "report-dead-band": "reports/paper/study.json",
    "report-dead-band-rl": "docs/data/report-paper.json",
}
#: what the pages read of a report's study.json (--slim keeps these; of each robot, its STUDY_ROBOT_KEYS)
STUDY_KEYS = ("config", "robot", "code_version", "methods", "summary", "paired_pos_rms", "robots", "timing")
STUDY_ROBOT_KEYS = ("robot_seed", "seed", "stats", "rl_stats")
LEARNED, PAPER, FLOOR, ORACLE = "mlp-structured", "paper", "floor", "oracle"
ON_FLOOR = 1.05  # a ratio to the floor at most this is called "on the floor"
K_INTERVAL = 2.0  # the coverage interval the pages quote: |e| <= 2 sigma
PLAN_NOTES = {
    "paper48": "φ = 0 grid",
    "varied-phi": "±2° checkerboard",
    "optimal48": "I-optimal over the reducer periods",
}
Src = dict[str, dict]


def pm(ms: list[float], d: int = 1) -> str:
    return f"{ms[0]:.{d}f} ± {ms[1]:.{d}f}"


def f(ms: list[float], d: int = 1) -> str:
    return f"{ms[0]:.{d}f}"


def pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def pct2(a: float, b: float) -> str:
    """Two shares as the pages print a pair: 95.0 / 95.7 %."""
    return f"{100 * a:.1f} / {100 * b:.1f} %"


def _setting(src: Src, name: str, setting: str = "paper48") -> dict:
    return src[name]["settings"][setting]


def _robots(doc: dict) -> str:
    """The robot seeds a study ran, as the pages print them: ``0–9``."""
    robots = doc["config"]["robots"]
    return f"{robots[0]}–{robots[-1]}" if len(robots) > 1 else f"{robots[0]}"


def _cov(cov: dict, axis: str, k: float = K_INTERVAL) -> float:
    i = min(range(len(cov["k"])), key=lambda j: abs(cov["k"][j] - k))
    return float(cov[axis][i])


def _runs_text(st: dict, what: str) -> str:
    return f"{st['runs']} {what}" if st["runs"] != 1 else f"1 {what.rstrip('s')}"


def _floor_words(held: float, dense: float) -> str:
    if held <= ON_FLOOR and dense <= ON_FLOOR:
        return "**on the floor**"
    return f"**{max(held, dense):.2f} × the floor**"


def _chosen(st: dict) -> str:
    c = st["cv_chosen"].get(LEARNED, {})
    return ", ".join(f"`{k}` on {v} of {st['runs']}" for k, v in sorted(c.items(), key=lambda kv: -kv[1])) or "—"


# --- README -------------------------------------------------------------------------------------


def _floor_sentence(m: dict, fl: dict, pp: dict) -> str:
    """What the structured model leaves over the repeated moves and on the dense grid, against its floor."""
    return (
        f"{pm(m['held_repeats_um'])} µm over the repeated moves and {pm(m['dense_um'])} µm on the dense grid: "
        f"{_floor_words(m['held_over_floor'][0], m['dense_over_floor'][0])} "
        f"({f(m['held_over_floor'], 2)} and {f(m['dense_over_floor'], 2)} × the simulator's true model class "
        f"fitted to the same noisy measurements, {f(fl['held_repeats_um'])} and {f(fl['dense_um'])} µm), where "
        f"the paper's method leaves {f(pp['held_repeats_um'])} and {f(pp['dense_um'])} µm"
    )


def headline(src: Src) -> str:
    """README's accuracy paragraph: robots 0-9 of the paper preset (the backlash study's from-home plan),
    the same robots without the dead band (the accuracy study), and the no-backlash report's featured robot."""
    bk, nb = _setting(src, "accuracy-backlash"), _setting(src, "accuracy-paper48")
    held = src["report-no-backlash"]["featured"]["held_out"]["stats"]
    ours, theirs = held[LEARNED]["pos_rms_mm"] * 1e3, held[PAPER]["pos_rms_mm"] * 1e3
    reps = src["accuracy-backlash"]["config"]["repeats"]
    m = nb["methods"][LEARNED]
    sentence = lambda st: _floor_sentence(st["methods"][LEARNED], st["methods"][FLOOR], st["methods"][PAPER])  # noqa: E731
    return (
        f"Over robots {_robots(src['accuracy-backlash'])} of the paper preset, whose servo reducers have a dead band "
        f"of 0.005–0.01°, the structured residual model leaves {sentence(bk)} ({reps} moves per held-out point "
        f"P1–P8, each from home; a dense grid of the calibration square). Without the dead band "
        f"(`paper-no-backlash`, `FourRRR-v0`'s robot) it leaves {f(m['held_repeats_um'])} and {f(m['dense_um'])} µm "
        f"({f(m['held_over_floor'], 2)} and {f(m['dense_over_floor'], 2)} × its floor), and on that preset's "
        f"embedded robot **{ours:.1f} µm** RMS on P1–P8 against {theirs:.1f} µm for the paper's method with IDW."
    )


# --- docs/accuracy.md ---------------------------------------------------------------------------

_COLUMNS = (
    ("held_single_um", 1),
    ("held_repeats_um", 1),
    ("held_bias_um", 1),
    ("dense_um", 1),
    ("dense_bias_um", 1),
    ("dense_over_held", 2),
    ("dense_over_held_bias", 2),
    ("held_over_floor", 2),
    ("dense_over_floor", 2),
)


def _methods_rows(doc: dict, st: dict) -> list[str]:
    rows = []
    for k, m in st["methods"].items():
        cells = [pm(m[key], d) for key, d in _COLUMNS]
        label = doc["labels"].get(k, k)
        if k == LEARNED:
            label, cells = f"**{label}**", [f"**{c}**" for c in cells]
        rows.append(f"| {label} | " + " | ".join(cells) + " |")
    return rows


def accuracy_table(src: Src, source: str = "accuracy-paper48") -> str:
    """docs/accuracy.md's full table of one study's ``paper48`` plan (``source``: its summary)."""
    doc = src[source]
    st = _setting(src, source)
    plans = len(doc["settings"])
    wall = f"wall time {doc['wall_s']:.0f} s" + (f" for the study's {plans} plans" if plans > 1 else "")
    reps = doc["config"]["repeats"]
    m = st["methods"][LEARNED]
    head = (
        f"| method | held-out 1 pass | held-out {reps} moves | held-out bias | dense | dense bias | dense / held-out "
        "| dense / held-out, bias | ÷ floor, held-out | ÷ floor, dense |"
    )
    return "\n".join(
        [
            f"{_runs_text(st, 'robots')}, noise seed {doc['config']['noise_seeds'][0]}, {st['n_poses']} poses, "
            f"{doc['config']['backend']}, preset `{doc['config']['preset']}`; {wall}. RMS $|\\delta(x, y)|$ in "
            "µm, true errors, mean ± std over the robots (the ratios: mean over the robots of each robot's ratio).",
            "",
            head,
            "|" + "---|" * 10,
            *_methods_rows(doc, st),
            "",
            f"The oracle's target-only floor (the scatter of its {reps} moves about each point's mean) is "
            f"{f(st['target_only_um'])} µm. The structured model is "
            f"{_floor_words(m['held_over_floor'][0], m['dense_over_floor'][0])}: {f(m['held_over_floor'], 2)} × on "
            f"P1..P8 over repeated moves and {f(m['dense_over_floor'], 2)} × on the dense grid, and "
            f"{m['held_repeats_um'][0] / st['target_only_um'][0]:.2f} × the oracle's target-only floor. Its "
            f"cross-validation chose {_chosen(st)} robots.",
        ]
    )


_BACKLASH_METHODS = ("paper", "geometric+idw", LEARNED, FLOOR, ORACLE)


def backlash_table(src: Src) -> str:
    """docs/accuracy.md's backlash column: every method with a dead band (the paper preset) and without
    one (``paper-no-backlash``, the same robots), from home and on the direction-varied plan."""
    p48, bk = src["accuracy-paper48"], src["accuracy-backlash"]
    cols = [
        ("no dead band (`paper-no-backlash`), `paper48`", p48, "paper48"),
        ("dead band (`paper`), `paper48`", bk, "paper48"),
        ("dead band (`paper`), `direction-varied`", bk, "direction-varied"),
    ]
    reps = bk["config"]["repeats"]
    head = "| method | " + " | ".join(c[0] for c in cols) + " |"
    rows = [head, "|---|" + "---|" * len(cols)]
    for k in _BACKLASH_METHODS:
        cells = []
        for _, doc, setting in cols:
            m = doc["settings"][setting]["methods"][k]
            ratio = "" if k == FLOOR else f" ({f(m['held_over_floor'], 2)} / {f(m['dense_over_floor'], 2)} ×)"
            cells.append(f"{f(m['held_repeats_um'])} / {f(m['dense_um'])}{ratio}")
        label = bk["labels"].get(k, k)
        rows.append(f"| {label} | " + " | ".join(cells) + " |")
    dv = bk["settings"]["direction-varied"]
    return "\n".join(
        [
            f"Robots {_robots(bk)} of each preset (the same geometry and transmission; the paper preset adds a dead band of "
            f"0.005–0.01° per servo), noise seed {bk['config']['noise_seeds'][0]}, {bk['config']['backend']}. "
            f"RMS $|\\delta(x, y)|$ in µm, held-out over {reps} moves per point / dense grid (÷ the fit floor "
            "of the same column: held-out / dense), mean over the robots; every move from home.",
            "",
            *rows,
            "",
            f"With the dead band the cross-validation chose {_chosen(bk['settings']['paper48'])} robots from home, "
            f"{_chosen(dv)} robots on `direction-varied`; without it {_chosen(p48['settings']['paper48'])} robots.",
        ]
    )


def independent_table(src: Src) -> str:
    """The learned model on robots drawn apart from the presets, with a dead band."""
    doc = src["backlash-independent"]
    lines = [
        "| robot (reducer) | plan | chosen | geometric + IDW | learned | floor | learned ÷ floor | learned ÷ geometric + IDW |",
        "|---|---|---|---|---|---|---|---|",
    ]
    worst, worse_than_idw = 0.0, 0
    for r in doc["rows"]:
        g, lr, fl = r["geometric+idw"], r[LEARNED], r[FLOOR]
        ratio = (lr["held_um"] / fl["held_um"], lr["dense_um"] / fl["dense_um"])
        if r["plan"] == "paper48":
            worst = max(worst, *ratio)
        worse_than_idw += int(lr["held_um"] > g["held_um"] or lr["dense_um"] > g["dense_um"])
        lines.append(
            f"| {r['robot']} (360°/{r['reducer_count']}, {r['reducer_harmonics']} h) | `{r['plan']}` | `{r['chosen']}` "
            f"| {g['held_um']:.1f} / {g['dense_um']:.1f} "
            f"| {lr['held_um']:.1f} / {lr['dense_um']:.1f} | {fl['held_um']:.1f} / {fl['dense_um']:.1f} "
            f"| {ratio[0]:.2f} / {ratio[1]:.2f} | {lr['held_um'] / g['held_um']:.2f} / {lr['dense_um'] / g['dense_um']:.2f} |"
        )
    return "\n".join(
        [
            f"{doc['robots']} robots, held-out over {doc['repeats']} moves / dense, RMS $|\\delta(x, y)|$ in µm, true errors.",
            "",
            *lines,
            "",
            f"From home (`paper48`, the issue's case) the learned model is at most {worst:.2f} × its floor; it is worse "
            f"than geometric + IDW on {worse_than_idw} of {len(doc['rows'])} rows.",
        ]
    )


def single_pass(src: Src) -> str:
    """The single-pass dense / held-out ratio per noise seed (the seeds study)."""
    p48 = _setting(src, "accuracy-paper48")
    st = _setting(src, "accuracy-seeds")
    seeds = st["per_noise_seed"]
    ratio = " / ".join(f(seeds[s][LEARNED]["dense_over_held"], 2) for s in seeds)
    floor = " / ".join(f(seeds[s][FLOOR]["dense_over_held"], 2) for s in seeds)
    held = " / ".join(f(seeds[s][LEARNED]["held_single_um"]) for s in seeds)
    m, fl, orc = (p48["methods"][k] for k in (LEARNED, FLOOR, ORACLE))
    return (
        f"On robots {_robots(src['accuracy-paper48'])} the single-pass ratio dense / held-out reads "
        f"{f(m['dense_over_held'], 2)} (the floor {f(fl['dense_over_held'], 2)}, the oracle "
        f"{f(orc['dense_over_held'], 2)} on the same noise streams); the ratio of the bias parts reads "
        f"{pm(m['dense_over_held_bias'], 2)} (floor {f(fl['dense_over_held_bias'], 2)}, oracle "
        f"{f(orc['dense_over_held_bias'], 2)}). Over robots {_robots(src['accuracy-seeds'])} and noise seeds "
        f"{', '.join(seeds)} ({st['runs']} campaigns) the single-pass ratio is {f(st['methods'][LEARNED]['dense_over_held'], 2)} "
        f"on average; per noise seed {ratio}, where the floor reads {floor}. The eight held-out single "
        f"passes per seed read {held} µm."
    )


def coverage(src: Src) -> str:
    st = _setting(src, "accuracy-paper48")
    cov = st["coverage"][LEARNED]
    a = cov["all"]
    ys = [_cov(c, "y") for c in cov["per_robot"].values()]
    return (
        f"**Coverage** of the predictive σ on the dense grid ({a['n']:,} targets, single pass, per axis, "
        f"$|e| \\le 2\\sigma$): **{pct(_cov(a, 'x'))} in $x$, {pct(_cov(a, 'y'))} in $y$** (a Gaussian: "
        f"{pct(math.erf(K_INTERVAL / math.sqrt(2)))}), {pct(_cov(a, 'both'))} both at once, "
        f"{pct(_cov(a, 'radial'))} radially against $\\sigma_r$. Per robot, $y$ is at {100 * min(ys):.1f}–"
        f"{pct(max(ys))}. At ±1σ it holds {pct2(_cov(a, 'x', 1.0), _cov(a, 'y', 1.0))} (Gaussian "
        f"{pct(math.erf(1 / math.sqrt(2)))}), at ±3σ {pct2(_cov(a, 'x', 3.0), _cov(a, 'y', 3.0))} "
        f"(Gaussian {pct(math.erf(3 / math.sqrt(2)))})."
    )


def seeds_coverage(src: Src) -> str:
    st = _setting(src, "accuracy-seeds")
    cov = st["coverage"][LEARNED]
    per = ", ".join(f"{pct2(_cov(c, 'x'), _cov(c, 'y'))} (seed {s})" for s, c in cov["per_noise_seed"].items())
    doc = src["accuracy-seeds"]
    rest = list(st["per_noise_seed"])[1:]  # the seeds beside the first, the other studies' one
    m = [st["per_noise_seed"][s][LEARNED] for s in rest]
    fl = [st["per_noise_seed"][s][FLOOR] for s in rest]
    mean = lambda rows, key: sum(r[key][0] for r in rows) / len(rows)  # noqa: E731
    return (
        f"Over robots {_robots(doc)} and noise seeds {', '.join(cov['per_noise_seed'])} ({st['runs']} campaigns, "
        f"`--robots {len(doc['config']['robots'])} --preset {doc['config']['preset']} --noise-seeds "
        f"{' '.join(map(str, doc['config']['noise_seeds']))}`, "
        f"{doc['wall_s']:.0f} s) the coverage at 2σ is "
        f"**{pct2(_cov(cov['all'], 'x'), _cov(cov['all'], 'y'))}** in $x$ / $y$; per noise seed {per}. "
        f"On seeds {', '.join(rest)} the structured model leaves {mean(m, 'held_repeats_um'):.2f} µm over the "
        f"repeated moves at P1..P8 (floor {mean(fl, 'held_repeats_um'):.2f}) and {mean(m, 'dense_um'):.2f} µm on "
        f"the dense grid (floor {mean(fl, 'dense_um'):.2f})."
    )


def plans_table(src: Src) -> str:
    doc = src["accuracy-plans"]
    lines = [
        f"Robots {_robots(doc)}, noise seed {doc['config']['noise_seeds'][0]}, "
        f"{doc['wall_s']:.0f} s; the structured model and its floor, RMS $|\\delta(x, y)|$ in µm:",
        "",
        "| plan | held-out, 10 moves | its floor | held-out bias | dense | its floor | dense bias | ÷ floor held-out / dense |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for plan, st in doc["settings"].items():
        m, fl = st["methods"][LEARNED], st["methods"][FLOOR]
        lines.append(
            f"| `{plan}` ({st['n_poses']} poses, {PLAN_NOTES.get(plan, plan)}) | {pm(m['held_repeats_um'])} | "
            f"{f(fl['held_repeats_um'])} | {f(m['held_bias_um'])} | {pm(m['dense_um'])} | {f(fl['dense_um'])} | "
            f"{f(m['dense_bias_um'])} | {f(m['held_over_floor'], 2)} / {f(m['dense_over_floor'], 2)} |"
        )
    return "\n".join(lines)


# --- docs/learned.md ----------------------------------------------------------------------------


def learned_table(src: Src) -> str:
    doc = src["accuracy-paper48"]
    st = _setting(src, "accuracy-paper48")
    reps = doc["config"]["repeats"]
    lines = [f"| method | held-out P1–P8, {reps} moves (µm) | dense grid (µm) |", "|---|---|---|"]
    for k, m in st["methods"].items():
        if k == ORACLE:
            continue
        label, a, b = doc["labels"].get(k, k), pm(m["held_repeats_um"]), pm(m["dense_um"])
        if k == LEARNED:
            label, a, b = f"**{label}**", f"**{a}**", f"**{b}**"
        lines.append(f"| {label} | {a} | {b} |")
    return "\n".join(lines)


def curve_table(src: Src) -> str:
    """docs/learned.md's learning curve: the structured model and its floor per budget, and the
    sentence of what the curve shows."""
    doc = src["accuracy-curve"]
    lines = [
        "| poses | held-out, 10 moves | floor | dense grid | floor | dense bias | its floor | cross-validation chose |",
        "|---|---|---|---|---|---|---|---|",
    ]
    held, dense, bias = [], [], []
    for setting, st in doc["settings"].items():
        m, fl = st["methods"][LEARNED], st["methods"][FLOOR]
        held.append(m["held_over_floor"][0])
        dense.append(m["dense_over_floor"][0])
        bias.append(m["dense_bias_um"][0])
        chose = ", ".join(f"`{k}` ×{v}" for k, v in sorted(st["cv_chosen"].get(LEARNED, {}).items()))
        poses = f"{int(setting):,}" + (" (grid)" if setting == "48" else "")
        lines.append(
            f"| {poses} | {pm(m['held_repeats_um'], 2)} | {f(fl['held_repeats_um'], 2)} | {pm(m['dense_um'], 2)} | "
            f"{f(fl['dense_um'], 2)} | {f(m['dense_bias_um'])} | {f(fl['dense_bias_um'])} | {chose} |"
        )
    first = next(iter(doc["settings"].values()))
    lines += [
        "",
        f"Robots {_robots(doc)}, wall time {doc['wall_s']:,.0f} s. The oracle's target-only floor "
        f"is {f(first['target_only_um'])} µm. Over the budgets the structured model is {min(held):.2f}–"
        f"{max(held):.2f} × its floor on the held-out points and {min(dense):.2f}–{max(dense):.2f} × on the dense "
        f"grid, and its dense bias part goes {bias[0]:.1f} → {bias[-1]:.1f} µm from the fewest poses to the most.",
    ]
    return "\n".join(lines)


def curve_coverage(src: Src) -> str:
    """docs/accuracy.md: the predictive σ's coverage at 2σ per budget of the learning curve."""
    doc = src["accuracy-curve"]
    parts, grid = [], ""
    for setting, st in doc["settings"].items():
        cov = st["coverage"][LEARNED]["all"]
        text = pct2(_cov(cov, "x"), _cov(cov, "y"))
        if setting == "48":
            grid = f"; on the grid of the same campaigns (48 poses) {text}"
        else:
            parts.append(f"{text} ({int(setting):,} poses)")
    n = next(iter(doc["settings"].values()))["coverage"][LEARNED]["all"]["n"]
    return (
        f"On the scattered plans of the learning curve (robots {_robots(doc)}, Halton poses, "
        f"{n:,} dense targets per budget) the per-axis coverage at 2σ is {', '.join(parts)} in $x$ / $y${grid}."
    )


# --- docs/reports.md and docs/rl.md: the paper report over ten robots ------------------------------

RL = "rl"


def _per_robot_um(study: dict, method: str) -> list[float]:
    """Each drawn robot's held-out RMS |δxy| [µm] of ``method`` (the RL row from its own record)."""
    key = "rl_stats" if method == RL else "stats"
    return [(r[key] if method == RL else r[key][method])["pos_rms_mm"] * 1e3 for r in study["robots"]]


REPORT_FOLDERS = {"report-dead-band": "reports/paper", "report-no-backlash": "reports/paper-no-backlash"}


def report_summary(src: Src, source: str = "report-no-backlash") -> str:
    """One committed report's command, wall time and what its structured model (and RL policies) leave."""
    study = src[source]
    s = study["summary"]["pos_rms_mm"]
    um = lambda k: f"{s[k]['mean'] * 1e3:.1f} ± {s[k]['std'] * 1e3:.1f}"  # noqa: E731
    t, cfg = study["timing"], study["config"]
    cmd = f"fourrrr report --preset {cfg['preset']} --robots {len(study['robots'])}" + (
        " --rl" if cfg.get("rl") else ""
    )
    engine = f"{t['engine']} workers" if t["engine"] != "local" else "local worker processes"
    rl = f" and {um(RL)} µm with its RL policies" if RL in s else ""
    return (
        f"The committed `{REPORT_FOLDERS[source]}/report.md` (`{cmd}`, {t['wall_s']:,.0f} s on {t['workers']} "
        f"{engine} of {t['cpu_count']} cores) leaves, over robots {study['robots'][0]['robot_seed']}–"
        f"{study['robots'][-1]['robot_seed']} on P1–P8 in one pass, {um(LEARNED)} µm with the structured model{rl}, "
        f"where the paper's method leaves {um(PAPER)} µm."
    )


def rl_table(src: Src, source: str = "report-no-backlash") -> str:
    """The RL row of a report's multi-robot table (``source``: its study), with the paired tests
    against the policy's base."""
    from scipy import stats

    study = src[source]
    s, paired = study["summary"]["pos_rms_mm"], study["paired_pos_rms"]
    rl, mlp = _per_robot_um(study, RL), _per_robot_um(study, LEARNED)
    n = len(rl)
    wins = sum(a < b for a, b in zip(rl, mlp, strict=True))
    t_p, w_p = stats.ttest_rel(rl, mlp).pvalue, stats.wilcoxon(rl, mlp).pvalue
    um = lambda k: f"{s[k]['mean'] * 1e3:.1f} ± {s[k]['std'] * 1e3:.1f}"  # noqa: E731
    vs_paper = lambda k: f"{paired[k]['wins']} / {paired[k]['n']}"  # noqa: E731
    return "\n".join(
        [
            "| method | RMS \\|δxy\\| (µm) | better than the paper's method | better than the structured MLP |",
            "|---|---|---|---|",
            f"| paper: linear + IDW | {um(PAPER)} | — | — |",
            f"| ours: MLP structured | {um(LEARNED)} | {vs_paper(LEARNED)} | — |",
            f"| ours: RL policy | {um(RL)} | {vs_paper(RL)} (paired t-test p = {paired[RL]['t_p']:.1e}) | "
            f"{wins} / {n} (p = {t_p:.2g}, Wilcoxon {w_p:.2g}) |",
            "",
            f"Per robot the policy leaves {min(rl):.1f} to {max(rl):.1f} µm where its base leaves {min(mlp):.1f} to "
            f"{max(mlp):.1f} µm. The study took {study['timing']['wall_s']:,.0f} s on {study['timing']['workers']} "
            f"{study['timing']['engine']} workers; one policy "
            f"{min(v for k, v in study['timing']['job_wall_s'].items() if k.startswith('rl-trained')):,.0f}–"
            f"{max(v for k, v in study['timing']['job_wall_s'].items() if k.startswith('rl-trained')):,.0f} s.",
        ]
    )


#: (page, block name) -> (the sources it reads, what renders it)
BLOCKS: dict[tuple[str, str], tuple[tuple[str, ...], Callable[[Src], str]]] = {
    ("README.md", "accuracy"): (("report-no-backlash", "accuracy-paper48", "accuracy-backlash"), headline),
    ("docs/accuracy.md", "accuracy-paper"): (
        ("accuracy-backlash",),
        lambda src: accuracy_table(src, "accuracy-backlash"),
    ),
    ("docs/accuracy.md", "accuracy-paper48"): (("accuracy-paper48",), accuracy_table),
    ("docs/accuracy.md", "single-pass"): (("accuracy-paper48", "accuracy-seeds"), single_pass),
    ("docs/accuracy.md", "coverage"): (("accuracy-paper48",), coverage),
    ("docs/accuracy.md", "seeds-coverage"): (("accuracy-seeds",), seeds_coverage),
    ("docs/accuracy.md", "plans"): (("accuracy-plans",), plans_table),
    ("docs/accuracy.md", "curve-coverage"): (("accuracy-curve",), curve_coverage),
    ("docs/accuracy.md", "backlash"): (("accuracy-paper48", "accuracy-backlash"), backlash_table),
    ("docs/accuracy.md", "backlash-independent"): (("backlash-independent",), independent_table),
    ("docs/learned.md", "ten-robots"): (("accuracy-paper48",), learned_table),
    ("docs/learned.md", "learning-curve"): (("accuracy-curve",), curve_table),
    ("docs/reports.md", "report-no-backlash"): (("report-no-backlash",), report_summary),
    ("docs/reports.md", "report-dead-band"): (
        ("report-dead-band",),
        lambda src: report_summary(src, "report-dead-band"),
    ),
    ("docs/rl.md", "rl-ten-robots"): (("report-no-backlash",), rl_table),
    ("docs/rl.md", "rl-backlash"): (("report-dead-band-rl",), lambda src: rl_table(src, "report-dead-band-rl")),
}


def slim(study: dict) -> dict:
    """A report's study.json with only what the pages read (``STUDY_KEYS``): 1 MB becomes ~70 kB."""
    out = {k: study[k] for k in STUDY_KEYS}
    out["robots"] = [{k: r[k] for k in STUDY_ROBOT_KEYS} for r in study["robots"]]
    return out


def main() -> None:
    import argparse
    import json
    from pathlib import Path

    ap = argparse.ArgumentParser(description="Copy a report's study.json into docs/data/, slimmed (render.py renders)")
    ap.add_argument("--slim", nargs=2, metavar=("STUDY_JSON", "OUT_JSON"), required=True)
    args = ap.parse_args()
    src, out = map(Path, args.slim)
    if out.resolve() == src.resolve():
        raise SystemExit(f"{out}: the output would replace its input")
    from fourrrr.io.files import atomic_write_text

    atomic_write_text(out, json.dumps(slim(json.loads(src.read_text(encoding="utf-8"))), indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
