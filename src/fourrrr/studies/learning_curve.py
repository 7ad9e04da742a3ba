"""The learning curve of the study's jobs: held-out RMS position error against the measurement budget
(scrambled Halton plans, :func:`fourrrr.studies.story.budget_plan`) for drawn robots of a preset, every
fitted method scored as the story scores it. (The accuracy study's budget mode,
``python training/train_residual.py --learning-curve``, adds the floors and the dense grid.)"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from fourrrr.compensation.registry import BEFORE, METHODS
from fourrrr.compensation.residual_mlp import DEFAULTS as HP
from fourrrr.compensation.residual_mlp import Hyperparameters
from fourrrr.console import bar_disabled
from fourrrr.evaluation import metrics
from fourrrr.io.shipped import DEFAULT_CURVE_PNG
from fourrrr.measure import LaserTracker, run_campaign
from fourrrr.model.description import DEFAULT_ROBOT, RobotDescription, expect_robot
from fourrrr.studies.story import budget_plan, evaluate, fit_all, log_unless_quiet


def learning_curve(
    budgets=(24, 48, 100, 200, 400),
    seeds: int = 5,
    out_png: str | None = DEFAULT_CURVE_PNG,
    *,
    robot: RobotDescription = DEFAULT_ROBOT,
    preset: str = "paper",
    backend: str = "pymunk",
    hp: Hyperparameters = HP,
    progress: bool = True,
    quiet: bool = False,
    lab_of: Callable[[int], Any] | None = None,
) -> dict:
    """Held-out RMS position error against measurement budget, for robots ``robot_seed = 0..seeds-1``.
    ``lab_of(robot_seed)``: the simulated lab (``evaluation.instrument_study.SimulatedLab``) whose
    instrument reads that robot, scored at the tool point in its frame (None: the paper's tracker).

    Returns ``{"budgets": [...], "rms_um": {method: (seeds, budgets) array}}`` and writes a PNG.
    """
    from tqdm import tqdm

    from fourrrr.compensation.residual_mlp import MLPTrainConfig
    from fourrrr.robots.presets import make_robot

    desc = expect_robot(robot, "learning_curve")
    budgets = [int(b) for b in budgets]
    curve_methods = [k for k, m in METHODS.items() if m.fit is not None and k != BEFORE]
    rms = {k: np.full((seeds, len(budgets)), np.nan) for k in curve_methods}
    jobs = [(s, j) for s in range(seeds) for j in range(len(budgets))]
    for s, j in tqdm(jobs, desc="learning curve", unit="fit", file=sys.stderr, disable=bar_disabled(progress)):
        sim = make_robot(preset, backend=backend, seed=s, robot_seed=s, robot=desc)
        lab = None if lab_of is None else lab_of(s)
        plan = budget_plan(budgets[j], s, desc)
        if lab is None:
            m, registration = run_campaign(sim, LaserTracker(seed=[s, 1]), plan, progress=False), None
        else:
            m, registration = lab.campaign(sim, plan, [s, 1])
        comps = fit_all(
            m,
            MLPTrainConfig.of(hp, variant="structured", seed=s),
            MLPTrainConfig.of(hp, variant="pose", seed=s),
            robot=desc,
        )
        for k in curve_methods:
            if lab is None:
                e = evaluate(sim, comps[k], seed=s)["true"]
            else:
                e = lab.evaluate(sim, lab.framed(comps[k], registration), None, s)["true"]
            rms[k][s, j] = metrics.error_stats(e).pos_rms_mm * 1e3
    result = {"budgets": budgets, "rms_um": rms, "seeds": seeds}
    lines = [f"{'method':<22}" + "".join(f"{b:>10d}" for b in budgets)]
    for k in curve_methods:
        lines.append(f"{METHODS[k].table_label:<22}" + "".join(f"{v:>10.1f}" for v in np.mean(rms[k], axis=0)))
    result["table"] = (
        "Held-out RMS position error [µm], mean over robots 0.." + str(seeds - 1) + "\n" + "\n".join(lines)
    )
    log_unless_quiet(result["table"], quiet)
    if out_png:
        from matplotlib.figure import Figure
        from matplotlib.ticker import FixedLocator, NullLocator, ScalarFormatter

        from fourrrr.io.files import atomic_write_text, save_figure

        fig = Figure(figsize=(6.4, 4.4))
        ax = fig.add_subplot()
        for k in curve_methods:
            mu, sd = np.mean(rms[k], axis=0), np.std(rms[k], axis=0)
            ax.errorbar(budgets, mu, yerr=sd, marker="o", capsize=3, label=METHODS[k].table_label)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.xaxis.set_major_locator(FixedLocator(list(budgets)))
        ax.xaxis.set_major_formatter(ScalarFormatter())
        ax.xaxis.set_minor_locator(NullLocator())
        ax.set_xlabel("measured poses (48: the paper's grid; others: Halton)")
        ax.set_ylabel("RMS |δ(x, y)| on P1..P8 [µm]")
        ax.set_title(f"{desc.name}, '{preset}' robots 0..{seeds - 1}, true held-out error, mean ± std")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        save_figure(fig, out_png, dpi=110)
        data = {
            "budgets": list(budgets),
            "robots": seeds,
            "robot": desc.name,
            "preset": preset,
            "backend": backend,
            "rms_um": {k: np.asarray(rms[k]).tolist() for k in curve_methods},
        }
        atomic_write_text(Path(out_png).with_suffix(".json"), json.dumps(data, indent=1))
        log_unless_quiet(f"wrote {out_png} (+ {Path(out_png).with_suffix('.json').name})", quiet)
    return result
