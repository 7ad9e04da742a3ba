"""docs/benchmark.md from the figures of :mod:`fourrrr.rl.reference`: its tables, its statements and
its learning-curve figure (:func:`render`)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["FIGURE", "JSON", "PAGE", "aggregate", "render"]

PAGE = "benchmark.md"  # the page, in the output folder
FIGURE = "figures/benchmark_curves.png"  # its figure, relative to the page
JSON = "data/benchmark.json"  # the figures it is rendered from, relative to the page
STATIC_TASK = "FourRRR-v0"  # the task of the 2,000-measurement aim
EARLY_BUDGET = 2000  # measurements within which a method of ours should reach its gain [-]
EARLY_FRACTION = 0.9  # "reaches its gain": this fraction of its score at the largest budget [-]
#: What each geometric method is, in the methods table (fourrrr.rl.geometric).
GEOMETRIC_WHAT = {
    "static": "not RL: a ridge fit of the robot's 7n geometric errors through the error-transfer matrix "
    "Je_W to the measured errors, the ridge chosen on held-out runs (fall back to the base where no fit "
    "beats it there); the base at target − Je_W θ (`fourrrr.rl.geometric`)",
    "history": "as structured, with a dead band per servo: b_n times the sign of the joint's move from the "
    "previous target (n more parameters)",
    "structured": "as static, with the base's own joint-error basis (each servo's transmission error, "
    "periodic in its angle) beside the geometry: the shipped model class re-identified on the budget",
    "tracking": "not RL: the structured fit as the start of a Kalman filter of its parameters as a random walk, updated "
    "from every reading; its walk and a new run's start spread chosen on held-out runs by one-move-ahead "
    "prediction (nothing of the thermal model is known to it)",
}
LINE_STYLES = {"RL": "-", "supervised": "--", "model-based": ":"}  # the curves of each kind of method
CONFIDENCE = 0.95  # a difference counts where a paired t-test over the seeds finds it at this level [-]


def _mean_se(values: list[float]) -> tuple[float, float]:
    a = np.array([v for v in values if v is not None and math.isfinite(v)], dtype=np.float64)
    if a.size == 0:
        return math.nan, math.nan
    return float(a.mean()), float(a.std(ddof=1) / math.sqrt(a.size)) if a.size > 1 else math.nan


def aggregate(figures: dict[str, Any]) -> dict[tuple[str, str, int], dict[str, float]]:
    """(task, method, budget) -> mean and standard error over seeds of the score and of the RMS |δxy|
    of the method, its base and the floor [µm]."""
    groups: dict[tuple[str, str, int], list[dict[str, Any]]] = {}
    for r in figures["rows"]:
        groups.setdefault((r["task"], r["method"], int(r["measurements"])), []).append(r)
    out = {}
    for key, rows in groups.items():
        score, score_se = _mean_se([r["score"] for r in rows])
        um, um_se = _mean_se([r["um"] for r in rows])
        out[key] = {
            "score": score,
            "score_se": score_se,
            "um": um,
            "um_se": um_se,
            "base_um": _mean_se([r["base_um"] for r in rows])[0],
            "floor_um": _mean_se([r["floor_um"] for r in rows])[0],
            "seeds": len(rows),
            "fell_back": sum(bool(r.get("fell_back", False)) for r in rows),
        }
    return out


def _fmt(v: float, se: float, digits: int = 0) -> str:
    if not math.isfinite(v):
        return "n/a"
    return f"{v:.{digits}f}" + ("" if not math.isfinite(se) else f" ± {se:.{digits}f}")


def _paired(figures: dict[str, Any], task: str, budget: int, a: str, b: str) -> npt.NDArray[np.float64]:
    """Per seed that scored both at ``budget`` on ``task``, how much lower ``a``'s RMS error is than
    ``b``'s [µm] (positive: ``a`` is better; finite ones). The error, not the score: a seed's score is
    divided by its own base-to-floor gap, which would add the seeds' spread of that gap to a difference
    both methods made on the same sequence."""
    um: dict[str, dict[int, float]] = {a: {}, b: {}}
    for r in figures["rows"]:
        if r["task"] == task and int(r["measurements"]) == budget and r["method"] in um:
            um[r["method"]][int(r["seed"])] = float(r["um"])
    seeds = sorted(set(um[a]) & set(um[b]))
    d = np.array([um[b][s] - um[a][s] for s in seeds], dtype=np.float64)
    return d[np.isfinite(d)]


def _compare(figures: dict[str, Any], task: str, budget: int, a: str, b: str) -> int:
    """+1 where method ``a`` leaves less error than ``b``, -1 the other way, 0 where the data cannot
    tell: a paired t-test of :func:`_paired`'s differences over the seeds at CONFIDENCE (two-sided).
    Paired, because both are scored on each seed's same evaluation sequence and robot noise."""
    from scipy import stats

    d = _paired(figures, task, budget, a, b)
    if d.size < 2:
        return 0
    se = float(d.std(ddof=1) / math.sqrt(d.size))
    mean = float(d.mean())
    if se == 0:  # the same difference on every seed
        return int(np.sign(mean))
    bound = float(stats.t.ppf(0.5 + CONFIDENCE / 2, d.size - 1)) * se
    return 1 if mean > bound else -1 if mean < -bound else 0


def _best(agg: dict, task: str, methods: list[str], budget: int) -> tuple[str, dict[str, float]] | None:
    cands = [(m, agg[(task, m, budget)]) for m in methods if (task, m, budget) in agg]
    cands = [c for c in cands if math.isfinite(c[1]["score"])]
    return max(cands, key=lambda c: c[1]["score"]) if cands else None


def statements(figures: dict[str, Any]) -> list[str]:
    """What the figures say, plainly: per task and budget whether the best RL method, and the best
    model-based one, beats the best supervised variant, and the two aims of the issue."""
    from fourrrr.rl.reference_setup import method_kind

    agg = aggregate(figures)
    methods = figures["methods"]
    kinds = {k: [m for m in methods if method_kind(m) == k] for k in ("RL", "supervised", "model-based")}
    sup = kinds["supervised"]
    verdicts = {1: "beats", 0: "is level with", -1: "is behind"}
    lines = []
    for t in figures["tasks"]:
        task = t["env_id"]
        for kind in ("RL", "model-based"):
            parts = []
            for b in figures["budgets"]:
                best, best_sup = _best(agg, task, kinds[kind], b), _best(agg, task, sup, b)
                if best is None or best_sup is None:
                    continue
                verdict = verdicts[_compare(figures, task, b, best[0], best_sup[0])]
                d = _paired(figures, task, b, best[0], best_sup[0])
                parts.append(
                    f"{b:,}: {kind} {verdict} the supervised baseline ({best[0]} {best[1]['score']:.0f} against "
                    f"{best_sup[0]} {best_sup[1]['score']:.0f}; better on {int((d > 0).sum())} of {d.size} seeds)"
                )
            if parts:
                lines.append(f"**{task}**, best {kind} method by measurements: " + "; ".join(parts) + ".")
    ours = [m for m in methods if "ours" in m]
    budgets = figures["budgets"]
    if STATIC_TASK in [t["env_id"] for t in figures["tasks"]] and EARLY_BUDGET in budgets:
        for m in ours:
            early, last = agg.get((STATIC_TASK, m, EARLY_BUDGET)), agg.get((STATIC_TASK, m, max(budgets)))
            if early is None or last is None or not math.isfinite(last["score"]):
                continue
            reached = last["score"] > 0 and early["score"] >= EARLY_FRACTION * last["score"]
            lines.append(
                f"Aim, {m} on {STATIC_TASK}: at {EARLY_BUDGET:,} measurements it scores {early['score']:.0f}, "
                f"{'' if reached else 'not '}within {100 * EARLY_FRACTION:.0f} % of its {last['score']:.0f} at "
                f"{max(budgets):,}: the aim is {'met' if reached else 'not met'}."
            )
    for t in figures["tasks"]:
        task = t["env_id"]
        if task == STATIC_TASK or not ours or not sup:
            continue
        for kind in ("RL", "model-based"):
            mine = [m for m in ours if method_kind(m) == kind]
            wins, every_seed = [], []
            for b in budgets:
                best_ours, best_sup = _best(agg, task, mine, b), _best(agg, task, sup, b)
                if best_ours and best_sup:
                    wins.append(_compare(figures, task, b, best_ours[0], best_sup[0]) > 0)
                    d = _paired(figures, task, b, best_ours[0], best_sup[0])
                    every_seed.append(bool(d.size) and bool((d > 0).all()))
            if wins:
                lines.append(
                    f"Aim, a method of ours ({kind}) beating the supervised baseline on {task}: "
                    + ("met at every budget" if all(wins) else f"met at {sum(wins)} of {len(wins)} budgets")
                    + f" by the t-test; better on every seed at {sum(every_seed)} of {len(every_seed)}."
                )
    return lines


def plot(figures: dict[str, Any], path: Path) -> Path:
    """The learning curves: the score over measurements, one panel per task, mean ± standard error."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from fourrrr.io.files import save_figure
    from fourrrr.rl.reference_setup import method_kind

    agg = aggregate(figures)
    tasks = [t["env_id"] for t in figures["tasks"]]
    cmap = plt.get_cmap("tab20")
    colours = [cmap(i) for i in (*range(0, 20, 2), *range(1, 20, 2))]  # the dark ones first
    fig, axes = plt.subplots(1, len(tasks), figsize=(5.2 * len(tasks), 4.0), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        for m in figures["methods"]:
            pts = [(b, agg[(task, m, b)]) for b in figures["budgets"] if (task, m, b) in agg]
            if pts:
                ax.errorbar(
                    [p[0] for p in pts],
                    [p[1]["score"] for p in pts],
                    [0.0 if not math.isfinite(p[1]["score_se"]) else p[1]["score_se"] for p in pts],
                    marker="o",
                    ms=3,
                    capsize=2,
                    ls=LINE_STYLES[method_kind(m)],
                    color=colours[figures["methods"].index(m) % len(colours)],  # one per method, in every panel
                    label=m,
                )
        ax.axhline(100, color="grey", lw=0.8, ls=":")
        ax.axhline(0, color="black", lw=0.8)
        ax.set_xscale("log")
        ax.set_xlabel("measurements")
        ax.set_ylabel("normalised score (0 base, 100 its floor)")
        ax.set_title(task)
    for ax in axes[0]:  # each panel its own: the drift task has a method the others do not
        ax.legend(fontsize=6, loc="best")
    fig.tight_layout()
    out = save_figure(fig, path, dpi=110)
    plt.close(fig)
    return out


def page(figures: dict[str, Any]) -> str:
    """The page's Markdown."""
    from fourrrr.rl.reference_setup import FEEDBACK_METHODS, method_kind

    agg = aggregate(figures)
    budgets = figures["budgets"]
    n_seeds = len(figures["seeds"])
    lines = [
        "# RL benchmark: reference results",
        "",
        "<!-- generated by `python -m fourrrr.rl.reference --out docs`; edit fourrrr/rl/reference_page.py -->",
        "",
        "What a policy trained in the registered tasks reaches for a given number of tracker measurements,",
        "and what a plain regression of the measured error reaches with the same number: the",
        "**equal-budget supervised baseline** an RL method has to beat. Beside them, model-based methods",
        "of ours (a geometric re-identification, and a filter that follows a drifting robot): not RL, the",
        "mark of what the same measurements allow. Regenerate this page, its figure and its JSON",
        "(`docs/data/benchmark.json`) with",
        "",
        "```bash",
        "python -m fourrrr.rl.reference --out docs          # the jobs its journal does not hold yet, then the page",
        "python -m fourrrr.rl.reference --out docs --from-json docs/data/benchmark.json   # the page only",
        "```",
        "",
        "The journal (`docs/data/benchmark.journal.jsonl`) holds every finished job (task, method, seed);",
        "a run does only what it lacks. Without it the command runs every task, method and seed anew",
        "(about 4.7 CPU-hours of jobs: with 2 workers on 2 cores about 2.5 hours).",
        "",
        "## Protocol",
        "",
        "- **Score** ([Environment](environment.md), `python -m fourrrr.rl.benchmark`): "
        "100 (e_base − e) / (e_base − e_floor), e the RMS true |δxy| at P1..P8, each approached 20 times from "
        "random previous targets; e_floor the base's target-only floor on the same sequence (the scatter "
        "about each point's mean: what a compensator of the target alone can at best reach). 0 is the base, "
        "100 the floor; **above 100 a method uses the approach** (only a task where the history matters "
        "leaves room there). On `FourRRR-Drift-v0` the robot drifts through the sequence (the same thermal "
        "history for every method), the methods that read the last measured error command move by move, "
        "and e_floor is the **oracle-tracking floor**: the target-only floor of the errors less what the "
        "drift did to each move, what a compensator that knows the temperature could reach.",
        f"- **Seeds:** {', '.join(map(str, figures['seeds']))}; seed s trains (or collects) with seed s and "
        f"is scored on evaluation seed s. Mean ± standard error over the {n_seeds} seeds. Where the page "
        "says one method beats another, a paired t-test over the seeds finds its RMS error lower at "
        f"{100 * CONFIDENCE:.0f} % (two-sided; with 3 seeds the mean difference must exceed 4.3 of its "
        "standard errors). Paired, because each seed's two errors are on the same sequence; the error, "
        "not the score, because a seed's score is divided by its own base-to-floor gap. The compared "
        "methods are the best of each kind by mean score, which favours them a little.",
        f"- **Budgets:** {', '.join(f'{b:,}' for b in budgets)} measurements, every env step and every "
        "episode's home move counted. An RL run is one run to the largest budget, scored when it passes "
        "each (its policy then); the supervised baseline fits on the first m measurements of one "
        "collection (64 robots at once in the task's vector env, zero corrections), the geometric ones on "
        "the first m of a collection of 10 at once (longer histories of each, to see a drift in). Each of "
        "these robots is a run of the task's one robot, with its own noise and thermal history.",
        f"- **Simulator:** the {figures['backend']} equilibrium (the same physics as pymunk's), the "
        "task's preset robot.",
        "- **Base compensator:** the shipped structured model of the task's robot: `models/residual_mlp.json` "
        "for the 4RRR tasks, `models/residual_mlp_3rrr-120.json` for `ThreeRRR-v0` (what "
        "`python training/train_residual.py --robot 3rrr-120 --preset paper-no-backlash` trains: its 48 poses, "
        "each from home; both are models of the robot without the reducers' dead band).",
        "",
        "## Methods",
        "",
        "All RL methods train in the project's RL env options (action 3e-4 rad per unit, reward −1 per "
        "10 µm squared, 50-step episodes) and change only these settings of `fourrrr.rl.RLSettings`:",
        "",
        "| method | settings |",
        "|---|---|",
    ]
    for m in figures["methods"]:
        if m.startswith("geometric"):
            what = GEOMETRIC_WHAT[m.removeprefix("geometric, ").removesuffix(" (ours)")]
        elif m.startswith("supervised"):
            what = (
                "MLP of the measured error on the target"
                + (" and the previous target" if m.endswith("history") else "")
                + "; the base at target − prediction; a fifth held out to stop the fit, fall back to the base "
                "where it does not beat it there (`fourrrr.rl.supervised`)"
            )
        else:
            over = figures.get("rl_methods", {}).get(m, {})
            what = (
                ", ".join(f"{k}={v}" for k, v in over.items())
                or "train_rl.py's defaults (error-model critic, hindsight twins)"
            )
        lines.append(f"| {m} | {what} |")
    lines += ["", "## Results", "", f"![learning curves]({FIGURE})", ""]
    for t in figures["tasks"]:
        task = t["env_id"]
        first = next((agg[(task, m, budgets[-1])] for m in figures["methods"] if (task, m, budgets[-1]) in agg), None)
        lines += [f"### {task} ({t['robot']}, preset {t['preset']})", ""]
        if first is not None:
            lines += [
                f"Base {first['base_um']:.2f} µm, {'oracle-tracking' if t.get('drift') else 'target-only'} floor "
                f"{first['floor_um']:.2f} µm (RMS true |δxy| at P1..P8, mean over seeds). Score by measurements; "
                "last column the RMS |δxy| at the largest budget.",
                "",
            ]
        lines.append("| method | " + " | ".join(f"{b:,}" for b in budgets) + f" | µm at {budgets[-1]:,} |")
        lines.append("|---|" + "---|" * (len(budgets) + 1))
        shown = [m for m in figures["methods"] if m not in FEEDBACK_METHODS or t.get("drift", False)]
        for m in shown:  # a feedback method reads what only a drift task observes
            cells = [
                _fmt(agg[(task, m, b)]["score"], agg[(task, m, b)]["score_se"]) if (task, m, b) in agg else ""
                for b in budgets
            ]
            last = agg.get((task, m, budgets[-1]))
            um = "" if last is None else _fmt(last["um"], last["um_se"], 2)
            lines.append(f"| {m} | " + " | ".join(cells) + f" | {um} |")
        short = [
            f"{m} ({'no seed' if (task, m, budgets[-1]) not in agg else str(agg[(task, m, budgets[-1])]['seeds']) + ' of ' + str(n_seeds) + ' seeds'})"
            for m in shown
            if (task, m, budgets[-1]) not in agg or agg[(task, m, budgets[-1])]["seeds"] < n_seeds
        ]
        if short:
            lines += [
                "",
                f"**Not run to the end in this release:** {', '.join(short)}; their cells are the seeds that were.",
            ]
        for kind in ("supervised", "model-based"):
            fits = [agg[(task, m, b)] for m in shown if method_kind(m) == kind for b in budgets if (task, m, b) in agg]
            fell = sum(f["fell_back"] for f in fits)
            if fell:
                what = "supervised" if kind == "supervised" else "geometric"
                n_fits = sum(f["seeds"] for f in fits)
                lines += ["", f"The {what} fit fell back to the base in {fell} of its {n_fits} fits on this task."]
        lines.append("")
    lines += ["## What the figures say", ""]
    lines += [f"- {s}" for s in statements(figures)]
    lines.append("")
    return "\n".join(lines)


def render(figures: dict[str, Any], out: Path) -> list[Path]:
    """Write the page and its figure into ``out`` (atomically); the paths written."""
    from fourrrr.io.files import atomic_write_text, check_output

    check_output(out / PAGE, "benchmark page")
    fig = plot(figures, out / FIGURE)
    return [fig, atomic_write_text(out / PAGE, page(figures))]
