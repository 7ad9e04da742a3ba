"""The whole story, as a library: campaign -> calibrate -> train -> evaluate -> Table V.

``run_story`` is what ``python training/train_residual.py`` runs: build the robot, run the
48-pose campaign (or read a lab's CSV), calibrate with the paper's method and ours, train the
residual MLPs (structured and pose-space), evaluate every compensator on the eight held-out
points P1..P8 (return home between poses, the same servo-noise stream for every method), print a
Table V-style comparison and save the chosen model. ``learning_curve`` is the budget study.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, cast

import numpy as np
import numpy.typing as npt

from fourrrr.calibration import CalibrationError, check_pose_count, identifiable_parameters, screen_outliers
from fourrrr.calibration.reidentify import ITERATION_LIMIT
from fourrrr.compensation.geometric import GeometricCompensator
from fourrrr.compensation.registry import BEFORE, DEFAULT_CALIBRATION, LEARNED_METHODS, METHODS, FitContext, fit_methods
from fourrrr.compensation.residual_mlp import DEFAULTS as HP
from fourrrr.compensation.residual_mlp import Hyperparameters
from fourrrr.console import bar_disabled
from fourrrr.errors import InputError
from fourrrr.evaluation import baseline as evaluation
from fourrrr.evaluation import metrics
from fourrrr.io.shipped import DEFAULT_CURVE_PNG, DEFAULT_RESIDUAL_OUT
from fourrrr.measure import LaserTracker, Measurements, read_csv, run_campaign, test_points
from fourrrr.measure import plan as named_plan
from fourrrr.model.description import RobotDescription, load_robot, paper_robot
from fourrrr.model.geometry import Geometry

if TYPE_CHECKING:
    from fourrrr.compensation.base import Compensator
    from fourrrr.compensation.residual_mlp import LearnedCompensator


def budget_plan(budget: int, seed: int = 0, robot: RobotDescription | None = None) -> npt.NDArray[np.float64]:
    """Calibration plan of ``budget`` poses over the robot's calibration square (the paper's: 120 mm),
    phi = 0, shape (budget, 3) [mm, mm, rad].

    48 -> the paper's 7 × 7 grid without home; any other budget: a scrambled Halton set (seeded),
    which never lands on a test point.
    """
    desc = load_robot(robot)
    if budget == 48:
        return named_plan("paper48", robot=desc)
    if budget < 8:
        raise InputError(f"budget must be >= 8 poses, got {budget}")
    from scipy.stats import qmc

    half = desc.workspace.calibration_half_width_mm
    pts = qmc.Halton(d=2, scramble=True, seed=seed).random(budget) * 2 * half - half
    return np.column_stack([pts, np.zeros(budget)])


def evaluate(
    robot,
    compensator,
    points: npt.NDArray[np.float64] | None = None,
    *,
    seed: int = 0,
    nominal_commands: bool = False,
) -> dict[str, npt.NDArray[np.float64]]:
    """``evaluation.evaluate`` with paired noise; ``nominal_commands`` evaluates the uncalibrated robot.

    points: poses (m, 3) [mm, mm, rad] (default: the robot's held-out points P1..P8).
    Returns ``{"true": (m, 3), "measured": (m, 3)}`` pose errors [mm, mm, rad].
    """
    desc = robot.geometry.robot
    pts = test_points(desc) if points is None else points
    comp = GeometricCompensator(Geometry.nominal(desc)) if nominal_commands else compensator
    ev = evaluation.evaluate(robot, comp, pts, seed=seed)
    if ev.true_errors is None:
        raise InputError("evaluate: the robot reports no true poses (a simulator is needed)")
    return {"true": ev.true_errors, "measured": ev.measured_errors}


@dataclass
class StoryResult:
    """What :func:`run_story` found. errors: method -> true errors at P1..P8 (n, 3) (None without a robot)."""

    errors: dict[str, npt.NDArray[np.float64]] | None
    measured_errors: dict[str, npt.NDArray[np.float64]] | None
    table: str
    model_path: Path | None
    uncertainty: dict[str, npt.NDArray[np.float64]] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    stats: dict[str, metrics.ErrorStats] = field(default_factory=dict)


def _log(msg: str, quiet: bool) -> None:
    if not quiet:
        print(msg, flush=True)


def _reidentification_unknowns(
    targets: npt.ArrayLike, harmonics: int, robot: RobotDescription | None = None
) -> tuple[int, int]:
    """(identifiable geometric parameters, Fourier coefficients) the structured MLP's re-identification solves for."""
    from fourrrr.compensation.residual_mlp import FourierFeatures

    desc = load_robot(robot)
    n = desc.n_chains
    width = FourierFeatures(int(harmonics), (0.0,) * n, (1.0,) * n).width
    return identifiable_parameters(targets, desc), n * width


def minimum_training_poses(
    targets: npt.ArrayLike, harmonics: int = HP.harmonics, robot: RobotDescription | None = None
) -> int:
    """Fewest poses :func:`fit_all` can determine its parameters from, on a plan of targets (m, 3).

    The geometric calibration needs ``calibration.minimum_poses`` (its identifiable parameters p);
    the structured MLP then re-identifies them jointly with a linear Fourier joint-error term per
    chain (``learned.reidentify``: n chains × ``FourierFeatures.width`` = 2n × harmonics coefficients),
    so its 3 equations per pose must at least match those p + 2nh unknowns (its ridge only holds what
    no pose sees). For the paper's 4RRR, 48 poses at phi = 0 carry 144 equations for the default 20 + 96.
    """
    from fourrrr.calibration.pose_count import minimum_poses

    desc = load_robot(robot)
    unknowns = sum(_reidentification_unknowns(targets, harmonics, desc))
    return max(minimum_poses(targets, DEFAULT_CALIBRATION, desc), -(-unknowns // 3))


def check_training_poses(
    targets: npt.ArrayLike,
    harmonics: int = HP.harmonics,
    robot: RobotDescription | None = None,
    select: bool = False,
) -> None:
    """Raise ``CalibrationError`` when targets (m, 3) are fewer than :func:`minimum_training_poses`
    at ``harmonics``, or with ``select`` (the cross-validation chooses the capacity, among the sizes
    these targets determine) at its smallest candidate."""
    from fourrrr.compensation.residual_mlp.selection import HARMONIC_CANDIDATES

    desc = load_robot(robot)
    t = np.asarray(targets, dtype=np.float64).reshape(-1, 3)
    check_pose_count(t, DEFAULT_CALIBRATION, desc)
    h = min(HARMONIC_CANDIDATES) if select else harmonics
    n, need = t.shape[0], minimum_training_poses(t, h, desc)
    if n < need:
        p, coef = _reidentification_unknowns(t, h, desc)
        nc = desc.n_chains
        at = f"the cross-validation's smallest basis, {h} harmonics" if select else f"--harmonics {h}"
        raise CalibrationError(
            f"{n} poses give {3 * n} equations, fewer than the {p + coef} unknowns of the structured MLP's "
            f"re-identification ({p} identifiable geometric parameters + {nc} chains × {coef // nc} "
            f"Fourier coefficients at {at}): measure at least {need} poses"
            + ("" if select else ", or lower --harmonics")
        )


def fit_all(
    m: Measurements,
    cfg_struct,
    cfg_pose,
    progress: bool = False,
    robot: RobotDescription | None = None,
    failed: dict[str, str] | None = None,
) -> dict[str, Compensator]:
    """Every method of the registry fitted on one measurement set of ``robot`` (default the paper's),
    in table order (nominal inverse kinematics first); a learned one whose config is None is left out.
    ``failed``: see ``compensation.registry.fit_methods``."""
    return fit_methods(FitContext(m, {"structured": cfg_struct, "pose": cfg_pose}, robot=robot), failed=failed)


def run_story(
    *,
    robot: str | RobotDescription | None = None,
    preset: str = "paper",
    robot_seed: int | None = None,
    seed: int = 0,
    backend: str = "pymunk",
    plan: str = "paper48",
    budget: int | None = None,
    measurements: str | None = None,
    out: str = DEFAULT_RESIDUAL_OUT,
    variant: str = "structured",
    hp: Hyperparameters = HP,
    progress: bool = True,
    quiet: bool = False,
) -> StoryResult:
    """The whole story (see module doc) on ``robot`` (a description, shipped name or TOML path;
    default the paper's 4RRR), the learned methods trained with ``hp``. Returns the figures; prints
    the table unless ``quiet``."""
    from fourrrr.compensation.residual_mlp import MLPTrainConfig
    from fourrrr.robots.presets import make_robot

    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    desc = load_robot(robot)
    sim = None
    if measurements is not None:
        m = read_csv(measurements, robot=desc)
        try:
            # before any fit: too few poses for what is trained, or rows that disagree with the rest
            check_training_poses(m.targets, hp.harmonics, desc, hp.select)
            screen = screen_outliers(
                m.targets, m.alpha_cmd, m.measured_poses, points=(m.m1, m.m2), nominal=Geometry.nominal(desc)
            )
            if screen.dropped:
                raise screen.error(m.targets)
        except CalibrationError as exc:
            raise exc.in_file(measurements, "nothing trained or written") from None
        _log(f"read {measurements}: {m.summary_line()}", quiet)
    else:
        targets = budget_plan(budget, seed, desc) if budget is not None else named_plan(plan, robot=desc)
        check_training_poses(targets, hp.harmonics, desc, hp.select)
        sim = make_robot(preset, backend=backend, seed=seed, robot_seed=robot_seed, robot=desc)
        m = run_campaign(sim, LaserTracker(seed=[seed, 1]), targets, progress=progress)
        _log(
            f"campaign ({desc.name}, {backend}, {preset}{'' if robot_seed is None else f'#{robot_seed}'}): "
            f"{m.summary_line()}",
            quiet,
        )
    points = test_points(desc)
    timings["campaign_s"] = time.perf_counter() - t0

    t1 = time.perf_counter()
    failed: dict[str, str] = {}
    comps = fit_all(
        m,
        MLPTrainConfig.of(hp, variant="structured", seed=seed, progress=progress),
        MLPTrainConfig.of(hp, variant="pose", seed=seed, progress=progress),
        progress,
        robot=desc,
        failed=failed,
    )
    timings["calibrate_train_s"] = time.perf_counter() - t1
    for k, why in failed.items():
        print(f"{METHODS[k].table_label}: not fitted, so not in the table: {why}", file=sys.stderr, flush=True)
    for k in LEARNED_METHODS.values():
        if k in comps:
            _log(f"{METHODS[k].table_label}: {training_line(cast('LearnedCompensator', comps[k]))}", quiet)

    # the learned methods are fitted as LearnedCompensator
    chosen = cast("LearnedCompensator", comps[LEARNED_METHODS["structured" if variant == "structured" else "pose"]])
    model_path = None
    if out:
        model_path = Path(out)
        chosen.meta["uncertainty"] = {"test_points_sigma_mm_mm_rad": chosen.predict_sigma(points).tolist()}
        chosen.meta["source"] = (
            {"measurements_csv": str(measurements)}
            if measurements is not None
            else {
                "robot": desc.name,
                "preset": preset,
                "robot_seed": robot_seed,
                "noise_seed": seed,
                "backend": backend,
                "plan": plan if budget is None else f"halton{budget}",
            }
        )
        weights = chosen.save(model_path)
        _log(f"saved {model_path} (+ {Path(weights).name})", quiet)

    unc = {k: c.predict_sigma(points) for k, c in comps.items() if hasattr(c, "predict_sigma")}
    errors = measured = None
    stats: dict[str, metrics.ErrorStats] = {}
    if sim is None:
        table = "no simulator behind a lab CSV: nothing to evaluate on; the model was trained and saved."
    else:
        t2 = time.perf_counter()
        errors, measured = {}, {}
        for k, comp in comps.items():
            ev = evaluate(sim, comp, points, seed=seed)
            errors[k], measured[k] = ev["true"], ev["measured"]
        timings["evaluate_s"] = time.perf_counter() - t2
        label = {k: METHODS[k].table_label for k in errors}
        stats = {label[k]: metrics.error_stats(e) for k, e in errors.items()}
        # the paper's own Table V rows are its robot's: beside another robot's they would read as that robot's
        table = "True pose errors on the 8 held-out points P1..P8 (simulator truth):\n" + metrics.format_table_v(
            stats, before_key=label[BEFORE], paper=desc == paper_robot()
        )
        table += "\n\nPer held-out point (true errors):\n" + metrics.format_per_point(
            {label[k]: e for k, e in errors.items()}, points
        )
        mstats = {label[k]: metrics.error_stats(e) for k, e in measured.items()}
        table += "\n\nSame, as the laser tracker measured them:\n" + metrics.format_table_v(
            mstats, before_key=label[BEFORE], paper=False
        )
        for k, u in unc.items():
            table += (
                f"\n{label[k]}: predictive σ of the true error at P1..P8: "
                f"|xy| mean {np.mean(np.hypot(u[:, 0], u[:, 1])) * 1e3:.2f} µm, "
                f"phi mean {np.degrees(np.mean(u[:, 2])):.5f}°"
            )
    timings["total_s"] = time.perf_counter() - t0
    table += f"\n(total {timings['total_s']:.1f} s)"
    _log(table, quiet)
    return StoryResult(errors, measured, table, model_path, unc, timings, stats)


def training_line(comp: LearnedCompensator) -> str:
    """What a learned model's training chose and how its re-identification stopped, one line."""
    t = comp.meta.get("training", {})
    parts = []
    cv = t.get("cross_validation")
    if cv and "skipped" in cv:
        parts.append(f"cross-validation skipped: {cv['skipped']}")
    elif cv:
        curve = ", ".join(f"{c['candidate']} {c['rms_xy_um']:.1f}" for c in cv["curve"])
        parts.append(f"cross-validation (left-out RMS µm: {curve}) chose {cv['chosen']}")
    r = t.get("reidentification")
    if r:
        parts.append(
            f"re-identification: {r['iterations']} iterations, {r['stop']}"
            + (" (NOT CONVERGED: the fit was still moving)" if str(r["stop"]).startswith(ITERATION_LIMIT) else "")
            + f", fit RMS {r['fit_rms']:.2f} (noise units), {r['outlier_poses']} poses down-weighted as outliers"
        )
    rep = t.get("noise_sigma_mm_mm_rad")
    if rep:
        parts.append(f"noise σ x/y {rep[0] * 1e3:.2f}/{rep[1] * 1e3:.2f} µm")
    return "; ".join(parts) if parts else "trained as configured"


# --- learning curve ---------------------------------------------------------------------------


def learning_curve(
    budgets=(24, 48, 100, 200, 400),
    seeds: int = 5,
    out_png: str | None = DEFAULT_CURVE_PNG,
    *,
    robot: str | RobotDescription | None = None,
    preset: str = "paper",
    backend: str = "pymunk",
    hp: Hyperparameters = HP,
    progress: bool = True,
    quiet: bool = False,
) -> dict:
    """Held-out RMS position error against measurement budget, for robots ``robot_seed = 0..seeds-1``.

    Returns ``{"budgets": [...], "rms_um": {method: (seeds, budgets) array}}`` and writes a PNG.
    """
    from tqdm import tqdm

    from fourrrr.compensation.residual_mlp import MLPTrainConfig
    from fourrrr.robots.presets import make_robot

    desc = load_robot(robot)
    budgets = [int(b) for b in budgets]
    curve_methods = [k for k, m in METHODS.items() if m.fit is not None and k != BEFORE]
    rms = {k: np.full((seeds, len(budgets)), np.nan) for k in curve_methods}
    jobs = [(s, j) for s in range(seeds) for j in range(len(budgets))]
    for s, j in tqdm(jobs, desc="learning curve", unit="fit", file=sys.stderr, disable=bar_disabled(progress)):
        sim = make_robot(preset, backend=backend, seed=s, robot_seed=s, robot=desc)
        m = run_campaign(sim, LaserTracker(seed=[s, 1]), budget_plan(budgets[j], s, desc), progress=False)
        comps = fit_all(
            m,
            MLPTrainConfig.of(hp, variant="structured", seed=s),
            MLPTrainConfig.of(hp, variant="pose", seed=s),
            robot=desc,
        )
        for k in curve_methods:
            e = evaluate(sim, comps[k], seed=s)["true"]
            rms[k][s, j] = metrics.error_stats(e).pos_rms_mm * 1e3
    result = {"budgets": budgets, "rms_um": rms, "seeds": seeds}
    lines = [f"{'method':<22}" + "".join(f"{b:>10d}" for b in budgets)]
    for k in curve_methods:
        lines.append(f"{METHODS[k].table_label:<22}" + "".join(f"{v:>10.1f}" for v in np.mean(rms[k], axis=0)))
    result["table"] = (
        "Held-out RMS position error [µm], mean over robots 0.." + str(seeds - 1) + "\n" + "\n".join(lines)
    )
    _log(result["table"], quiet)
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
        _log(f"wrote {out_png} (+ {Path(out_png).with_suffix('.json').name})", quiet)
    return result
