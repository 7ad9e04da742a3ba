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
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import numpy.typing as npt

from fourrrr.calibration import CalibrationError, check_pose_count, identifiable_parameters, screen_outliers
from fourrrr.compensation.geometric import GeometricCompensator
from fourrrr.compensation.registry import BEFORE, DEFAULT_CALIBRATION, LEARNED_METHODS, METHODS, FitContext, fit_methods
from fourrrr.compensation.residual_mlp import DEFAULTS as HP
from fourrrr.errors import InputError
from fourrrr.evaluation import baseline as evaluation
from fourrrr.evaluation import metrics
from fourrrr.measure import TEST_POINTS, LaserTracker, Measurements, read_csv, run_campaign
from fourrrr.measure import plan as named_plan
from fourrrr.model.geometry import N_CHAINS, Geometry

if TYPE_CHECKING:
    from fourrrr.compensation.base import Compensator
    from fourrrr.compensation.residual_mlp import LearnedCompensator

SQUARE_HALF_WIDTH_MM = 60.0


def budget_plan(budget: int, seed: int = 0) -> npt.NDArray[np.float64]:
    """Calibration plan of ``budget`` poses over the 120 mm square, phi = 0, shape (budget, 3).

    48 -> the paper's 7 × 7 grid without home; any other budget: a scrambled Halton set (seeded),
    which never lands on a test point.
    """
    if budget == 48:
        return named_plan("paper48")
    if budget < 8:
        raise InputError(f"budget must be >= 8 poses, got {budget}")
    from scipy.stats import qmc

    pts = qmc.Halton(d=2, scramble=True, seed=seed).random(budget) * 2 * SQUARE_HALF_WIDTH_MM - SQUARE_HALF_WIDTH_MM
    return np.column_stack([pts, np.zeros(budget)])


def evaluate(
    robot, compensator, points: npt.NDArray[np.float64] = TEST_POINTS, *, seed: int = 0, nominal_commands: bool = False
) -> dict[str, npt.NDArray[np.float64]]:
    """``evaluation.evaluate`` with paired noise; ``nominal_commands`` evaluates the uncalibrated robot.

    Returns ``{"true": (n, 3), "measured": (n, 3)}`` pose errors [mm, mm, rad].
    """
    comp = GeometricCompensator(Geometry.nominal()) if nominal_commands else compensator
    ev = evaluation.evaluate(robot, comp, points, seed=seed)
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


def _reidentification_unknowns(targets: npt.ArrayLike, harmonics: int) -> tuple[int, int]:
    """(identifiable geometric parameters, Fourier coefficients) the structured MLP's re-identification solves for."""
    from fourrrr.compensation.residual_mlp import FourierFeatures

    width = FourierFeatures(int(harmonics), (0.0,) * N_CHAINS, (1.0,) * N_CHAINS).width
    return identifiable_parameters(targets), N_CHAINS * width


def minimum_training_poses(targets: npt.ArrayLike, harmonics: int = HP.harmonics) -> int:
    """Fewest poses :func:`fit_all` can determine its parameters from, on a plan of targets (n, 3).

    The geometric calibration needs ``calibration.minimum_poses`` (its identifiable parameters p);
    the structured MLP then re-identifies them jointly with a linear Fourier joint-error term per
    chain (``learned.reidentify``: ``N_CHAINS × FourierFeatures.width`` = 8 × harmonics coefficients),
    so its 3 equations per pose must at least match those p + 8 h unknowns (its ridge only holds what
    no pose sees). 48 poses at phi = 0 carry 144 equations for the default 20 + 96.
    """
    from fourrrr.calibration.identification import minimum_poses

    unknowns = sum(_reidentification_unknowns(targets, harmonics))
    return max(minimum_poses(targets, DEFAULT_CALIBRATION), -(-unknowns // 3))


def check_training_poses(targets: npt.ArrayLike, harmonics: int = HP.harmonics) -> None:
    """Raise ``CalibrationError`` when targets (n, 3) are fewer than :func:`minimum_training_poses`."""
    t = np.asarray(targets, dtype=np.float64).reshape(-1, 3)
    check_pose_count(t, DEFAULT_CALIBRATION)
    n, need = t.shape[0], minimum_training_poses(t, harmonics)
    if n < need:
        p, coef = _reidentification_unknowns(t, harmonics)
        raise CalibrationError(
            f"{n} poses give {3 * n} equations, fewer than the {p + coef} unknowns of the structured MLP's "
            f"re-identification ({p} identifiable geometric parameters + {N_CHAINS} chains × {coef // N_CHAINS} "
            f"Fourier coefficients at --harmonics {harmonics}): measure at least {need} poses, or lower --harmonics"
        )


def fit_all(m: Measurements, cfg_struct, cfg_pose, progress: bool = False) -> dict[str, Compensator]:
    """Every method of the registry fitted on one measurement set, in table order (nominal inverse
    kinematics first); a learned one whose config is None is left out."""
    return fit_methods(FitContext(m, {"structured": cfg_struct, "pose": cfg_pose}))


def run_story(
    *,
    preset: str = "paper",
    robot_seed: int | None = None,
    seed: int = 0,
    backend: str = "pymunk",
    plan: str = "paper48",
    budget: int | None = None,
    measurements: str | None = None,
    out: str = "models/residual_mlp.json",
    variant: str = "structured",
    epochs: int = HP.epochs,
    ensemble: int = HP.ensemble,
    hidden: int = HP.hidden,
    harmonics: int = HP.harmonics,
    lr: float = HP.lr,
    weight_decay: float = HP.weight_decay,
    progress: bool = True,
    quiet: bool = False,
) -> StoryResult:
    """The whole story (see module doc). Returns the figures; prints the table unless ``quiet``."""
    from fourrrr.compensation.residual_mlp import TrainConfig
    from fourrrr.robots.presets import make_robot

    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    robot = None
    if measurements is not None:
        m = read_csv(measurements)
        try:
            # before any fit: too few poses for what is trained, or rows that disagree with the rest
            check_training_poses(m.targets, harmonics)
            screen = screen_outliers(m.targets, m.alpha_cmd, m.measured_poses, points=(m.m1, m.m2))
            if screen.dropped:
                raise screen.error(m.targets)
        except CalibrationError as exc:
            raise exc.in_file(measurements, "nothing trained or written") from None
        _log(f"read {measurements}: {m.summary_line()}", quiet)
    else:
        targets = budget_plan(budget, seed) if budget is not None else named_plan(plan)
        check_training_poses(targets, harmonics)
        robot = make_robot(preset, backend=backend, seed=seed, robot_seed=robot_seed)
        m = run_campaign(robot, LaserTracker(seed=[seed, 1]), targets, progress=progress)
        _log(
            f"campaign ({backend}, {preset}{'' if robot_seed is None else f'#{robot_seed}'}): {m.summary_line()}", quiet
        )
    timings["campaign_s"] = time.perf_counter() - t0

    t1 = time.perf_counter()
    base: dict[str, Any] = dict(
        epochs=epochs,
        ensemble=ensemble,
        hidden=hidden,
        harmonics=harmonics,
        lr=lr,
        weight_decay=weight_decay,
        seed=seed,
        progress=progress,
    )
    comps = fit_all(m, TrainConfig(variant="structured", **base), TrainConfig(variant="pose", **base), progress)
    timings["calibrate_train_s"] = time.perf_counter() - t1

    # the learned methods are fitted as LearnedCompensator
    chosen = cast("LearnedCompensator", comps[LEARNED_METHODS["structured" if variant == "structured" else "pose"]])
    model_path = None
    if out:
        model_path = Path(out)
        chosen.meta["uncertainty"] = {"test_points_std_mm_mm_rad": chosen.predict_std(TEST_POINTS).tolist()}
        chosen.meta["source"] = (
            {"measurements_csv": str(measurements)}
            if measurements is not None
            else {
                "preset": preset,
                "robot_seed": robot_seed,
                "noise_seed": seed,
                "backend": backend,
                "plan": plan if budget is None else f"halton{budget}",
            }
        )
        chosen.save(model_path)
        _log(f"saved {model_path} (+ {model_path.with_suffix('.pt').name})", quiet)

    unc = {k: c.predict_std(TEST_POINTS) for k, c in comps.items() if hasattr(c, "predict_std")}
    errors = measured = None
    stats: dict[str, metrics.ErrorStats] = {}
    if robot is None:
        table = "no simulator behind a lab CSV: nothing to evaluate on; the model was trained and saved."
    else:
        t2 = time.perf_counter()
        errors, measured = {}, {}
        for k, comp in comps.items():
            ev = evaluate(robot, comp, seed=seed)
            errors[k], measured[k] = ev["true"], ev["measured"]
        timings["evaluate_s"] = time.perf_counter() - t2
        label = {k: METHODS[k].table_label for k in errors}
        stats = {label[k]: metrics.error_stats(e) for k, e in errors.items()}
        table = "True pose errors on the 8 held-out points P1..P8 (simulator truth):\n" + metrics.format_table_v(
            stats, before_key=label[BEFORE]
        )
        table += "\n\nPer held-out point (true errors):\n" + metrics.format_per_point(
            {label[k]: e for k, e in errors.items()}, TEST_POINTS
        )
        mstats = {label[k]: metrics.error_stats(e) for k, e in measured.items()}
        table += "\n\nSame, as the laser tracker measured them:\n" + metrics.format_table_v(
            mstats, before_key=label[BEFORE], paper=False
        )
        for k, u in unc.items():
            table += (
                f"\n{label[k]}: predictive std (ensemble spread) at P1..P8: "
                f"|xy| mean {np.mean(np.hypot(u[:, 0], u[:, 1])) * 1e3:.2f} µm, "
                f"phi mean {np.degrees(np.mean(u[:, 2])):.5f}°"
            )
    timings["total_s"] = time.perf_counter() - t0
    table += f"\n(total {timings['total_s']:.1f} s)"
    _log(table, quiet)
    return StoryResult(errors, measured, table, model_path, unc, timings, stats)


# --- learning curve ---------------------------------------------------------------------------


def learning_curve(
    budgets=(24, 48, 100, 200, 400),
    seeds: int = 5,
    out_png: str | None = "models/learning_curve.png",
    *,
    preset: str = "paper",
    backend: str = "pymunk",
    epochs: int = HP.epochs,
    ensemble: int = HP.ensemble,
    hidden: int = HP.hidden,
    harmonics: int = HP.harmonics,
    lr: float = HP.lr,
    weight_decay: float = HP.weight_decay,
    progress: bool = True,
    quiet: bool = False,
) -> dict:
    """Held-out RMS position error against measurement budget, for robots ``robot_seed = 0..seeds-1``.

    Returns ``{"budgets": [...], "rms_um": {method: (seeds, budgets) array}}`` and writes a PNG.
    """
    from tqdm import tqdm

    from fourrrr.compensation.residual_mlp import TrainConfig
    from fourrrr.robots.presets import make_robot

    budgets = [int(b) for b in budgets]
    curve_methods = [k for k, m in METHODS.items() if m.fit is not None and k != BEFORE]
    rms = {k: np.full((seeds, len(budgets)), np.nan) for k in curve_methods}
    base: dict[str, Any] = dict(
        epochs=epochs, ensemble=ensemble, hidden=hidden, harmonics=harmonics, lr=lr, weight_decay=weight_decay
    )
    jobs = [(s, j) for s in range(seeds) for j in range(len(budgets))]
    for s, j in tqdm(jobs, desc="learning curve", unit="fit", file=sys.stderr, disable=not progress):
        robot = make_robot(preset, backend=backend, seed=s, robot_seed=s)
        m = run_campaign(robot, LaserTracker(seed=[s, 1]), budget_plan(budgets[j], s), progress=False)
        comps = fit_all(
            m, TrainConfig(variant="structured", seed=s, **base), TrainConfig(variant="pose", seed=s, **base)
        )
        for k in curve_methods:
            e = evaluate(robot, comps[k], seed=s)["true"]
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
        ax.set_title(f"'{preset}' robots 0..{seeds - 1}, true held-out error, mean ± std")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        save_figure(fig, out_png, dpi=110)
        data = {
            "budgets": list(budgets),
            "robots": seeds,
            "preset": preset,
            "backend": backend,
            "rms_um": {k: np.asarray(rms[k]).tolist() for k in curve_methods},
        }
        atomic_write_text(Path(out_png).with_suffix(".json"), json.dumps(data, indent=1))
        _log(f"wrote {out_png} (+ {Path(out_png).with_suffix('.json').name})", quiet)
    return result
