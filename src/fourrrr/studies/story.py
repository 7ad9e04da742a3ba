"""The whole story, as a library: campaign -> calibrate -> train -> evaluate -> Table V.

``run_story`` is what ``python training/train_residual.py`` runs: build the robot, run the
48-pose campaign (or read a lab's CSV), calibrate with the paper's method and ours, train the
residual MLPs (structured and pose-space), evaluate every compensator on the eight held-out
points P1..P8 (return home between poses, the same servo-noise stream for every method), print a
Table V-style comparison and save the chosen model. ``learning_curve`` is the budget study.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import numpy.typing as npt

from fourrrr.calibration import (
    CalibrationError,
    approach_statement,
    screen_outliers,
)
from fourrrr.calibration.reidentify import ITERATION_LIMIT
from fourrrr.compensation.geometric import GeometricCompensator
from fourrrr.compensation.registry import BEFORE, LEARNED_METHODS, METHODS, FitContext, fit_methods
from fourrrr.compensation.residual_mlp import DEFAULTS as HP
from fourrrr.compensation.residual_mlp import Hyperparameters
from fourrrr.errors import InputError
from fourrrr.evaluation import baseline as evaluation
from fourrrr.evaluation import metrics
from fourrrr.io.shipped import DEFAULT_RESIDUAL_OUT
from fourrrr.measure import LaserTracker, Measurements, plan_approaches, run_campaign, test_points
from fourrrr.measure import plan as named_plan
from fourrrr.measure.instrument import DEFAULT_INSTRUMENT, Instrument
from fourrrr.model.description import DEFAULT_ROBOT, RobotDescription, expect_robot
from fourrrr.model.geometry import Geometry
from fourrrr.studies.training_poses import check_training_poses

if TYPE_CHECKING:
    from fourrrr.calibration.registration import Registration
    from fourrrr.compensation.base import Compensator
    from fourrrr.compensation.residual_mlp import LearnedCompensator


def budget_plan(budget: int, seed: int = 0, robot: RobotDescription = DEFAULT_ROBOT) -> npt.NDArray[np.float64]:
    """Calibration plan of ``budget`` poses over the robot's calibration square (the paper's: 120 mm),
    phi = 0, shape (budget, 3) [mm, mm, rad].

    48 -> the paper's 7 × 7 grid without home; any other budget: a scrambled Halton set (seeded),
    which never lands on a test point.
    """
    desc = expect_robot(robot, "budget_plan")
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


def log_unless_quiet(msg: str, quiet: bool) -> None:
    """Print ``msg`` (a progress line of the story) unless ``quiet``."""
    if not quiet:
        print(msg, flush=True)


def fit_all(
    m: Measurements,
    cfg_struct,
    cfg_pose,
    progress: bool = False,
    robot: RobotDescription = DEFAULT_ROBOT,
    failed: dict[str, str] | None = None,
) -> dict[str, Compensator]:
    """Every method of the registry fitted on one measurement set of ``robot`` (default the paper's),
    in table order (nominal inverse kinematics first); a learned one whose config is None is left out.
    ``failed``: see ``compensation.registry.fit_methods``."""
    return fit_methods(FitContext(m, {"structured": cfg_struct, "pose": cfg_pose}, robot=robot), failed=failed)


def run_story(
    *,
    robot: RobotDescription = DEFAULT_ROBOT,
    preset: str = "paper",
    robot_seed: int | None = None,
    seed: int = 0,
    backend: str = "pymunk",
    plan: str = "paper48",
    budget: int | None = None,
    measurements: str | None = None,
    instrument: Instrument | None = None,
    setup_seed: int = 0,
    out: str = DEFAULT_RESIDUAL_OUT,
    variant: str = "structured",
    hp: Hyperparameters = HP,
    progress: bool = True,
    quiet: bool = False,
) -> StoryResult:
    """The whole story (see module doc) on ``robot`` (default the paper's 4RRR), the learned
    methods trained with ``hp``: the campaign (or a lab's
    CSV), every method fitted, the chosen learned model saved at ``out``, every method evaluated on
    P1..P8. Returns the figures; prints the table unless ``quiet``. ``instrument``: the one that read
    the lab's ``measurements`` (default the paper's tracker), or that reads the simulated campaign in
    the setup ``setup_seed`` draws (``evaluation.instrument_study.simulated_lab``: metres away at any
    angle, its points mm off their mounts); its frame is registered, the saved model commands targets
    in that frame, and a simulated robot is scored at the tool point in that frame."""
    from fourrrr.compensation.residual_mlp import MLPTrainConfig

    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    desc = expect_robot(robot, "run_story")
    registration = None
    lab = None
    if measurements is not None:
        (m, registration), sim = _read_campaign(measurements, desc, hp, quiet, instrument), None
    else:
        from fourrrr.evaluation.instrument_study import simulated_lab

        lab = simulated_lab(instrument, setup_seed, robot_seed)
        m, sim, registration = _simulated_campaign(
            desc, preset, robot_seed, seed, backend, plan, budget, hp, progress, quiet, lab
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
            log_unless_quiet(f"{METHODS[k].table_label}: {training_line(cast('LearnedCompensator', comps[k]))}", quiet)
            if getattr(comps[k], "direction_dependent", False):  # its backlash term: what the plan lets it know
                log_unless_quiet(approach_statement(m.targets, m.alpha_cmd, m.approach_cmd), quiet)

    # the learned methods are fitted as LearnedCompensator
    chosen = cast("LearnedCompensator", comps[LEARNED_METHODS["structured" if variant == "structured" else "pose"]])
    model_path = None
    if out:
        source = (
            {"measurements_csv": str(measurements)}
            if measurements is not None
            else {
                "robot": desc.name,
                "preset": preset,
                "robot_seed": robot_seed,
                "noise_seed": seed,
                "backend": backend,
                "plan": plan if budget is None else f"halton{budget}",
                **({} if lab is None else {"instrument": lab.instrument.name, "setup_seed": setup_seed}),
            }
        )
        model_path = _save_model(chosen, Path(out), points, source, quiet, instrument, registration)

    reader = lab.instrument if lab is not None else instrument
    unc = {k: c.predict_sigma(points) for k, c in comps.items() if hasattr(c, "predict_sigma")}
    if reader is not None:  # a one-point instrument: no phi σ (nothing measured phi)
        from fourrrr.compensation.framed import unread_as_nan

        unc = {k: unread_as_nan(u, reader) for k, u in unc.items()}
    errors = measured = None
    stats: dict[str, metrics.ErrorStats] = {}
    if sim is None:
        table = "no simulator behind a lab CSV: nothing to evaluate on; the model was trained and saved."
    else:
        t2 = time.perf_counter()
        errors, measured = {}, {}
        for k, comp in comps.items():
            if lab is None:
                ev = evaluate(sim, comp, points, seed=seed)
            else:  # as the lab scores it: the tool point in its instrument's frame, at targets given there
                ev = lab.evaluate(sim, lab.framed(comp, registration), points, seed)
            errors[k], measured[k] = ev["true"], ev["measured"]
        timings["evaluate_s"] = time.perf_counter() - t2
        table, stats = _story_table(errors, measured, unc, points, desc, lab)
    timings["total_s"] = time.perf_counter() - t0
    table += f"\n(total {timings['total_s']:.1f} s)"
    log_unless_quiet(table, quiet)
    return StoryResult(errors, measured, table, model_path, unc, timings, stats)


def _read_campaign(
    path: str, desc: RobotDescription, hp: Hyperparameters, quiet: bool, instrument: Instrument | None = None
) -> tuple[Measurements, Registration | None]:
    """A lab's measurement CSV read by ``instrument`` (default the paper's tracker), registered into the
    base frame (:func:`fourrrr.compensation.calibrate.registered_measurements`), refused before any fit if
    it has too few poses for what is trained or rows that disagree with the rest. Returns the
    measurements and the registration (None for the paper's layout)."""
    from fourrrr.compensation.calibrate import registered_measurements
    from fourrrr.measure.readings import read_readings_csv

    inst = DEFAULT_INSTRUMENT if instrument is None else instrument
    readings = read_readings_csv(path, robot=desc, instrument=inst)
    try:
        m, registration = registered_measurements(readings, Geometry.nominal(desc))
        check_training_poses(m.targets, hp.harmonics, desc, hp.select)
        screen = screen_outliers(
            m.targets,
            m.alpha_cmd,
            m.measured_poses,
            points=(m.m1, m.m2) if registration is None else None,
            nominal=Geometry.nominal(desc),
            sigma=m.sigma,
        )
        if screen.dropped:
            raise screen.error(m.targets)
    except CalibrationError as exc:
        raise exc.in_file(path, "nothing trained or written") from None
    if registration is not None:
        log_unless_quiet(registration.report(), quiet)
    log_unless_quiet(f"read {path}: {m.summary_line()}", quiet)
    return m, registration


def _simulated_campaign(
    desc: RobotDescription,
    preset: str,
    robot_seed: int | None,
    seed: int,
    backend: str,
    plan: str,
    budget: int | None,
    hp: Hyperparameters,
    progress: bool,
    quiet: bool,
    lab: Any = None,
) -> tuple[Measurements, Any, Registration | None]:
    """The plan (or a Halton ``budget``) measured on the simulated robot, by the paper's tracker or by
    ``lab``'s instrument (registered): (measurements, robot, registration or None)."""
    from fourrrr.robots.presets import make_robot

    targets = budget_plan(budget, seed, desc) if budget is not None else named_plan(plan, robot=desc)
    approach = None if budget is not None else plan_approaches(plan, robot=desc)
    check_training_poses(targets, hp.harmonics, desc, hp.select)
    sim = make_robot(preset, backend=backend, seed=seed, robot_seed=robot_seed, robot=desc)
    registration = None
    if lab is None:
        m = run_campaign(sim, LaserTracker(seed=[seed, 1]), targets, progress=progress, approach_from=approach)
    else:
        log_unless_quiet(f"simulated setup (the truth a lab does not know): {lab.setup.text()}", quiet)
        m, registration = lab.campaign(sim, targets, [seed, 1], progress, approach_from=approach)
        log_unless_quiet(registration.report(), quiet)
    tag = "" if robot_seed is None else f"#{robot_seed}"
    log_unless_quiet(f"campaign ({desc.name}, {backend}, {preset}{tag}): {m.summary_line()}", quiet)
    return m, sim, registration


def _save_model(
    chosen: LearnedCompensator,
    path: Path,
    points,
    source: dict,
    quiet: bool,
    instrument: Instrument | None = None,
    registration: Registration | None = None,
) -> Path:
    """The chosen model saved with its predictive σ at P1..P8 and where its data came from, recording the
    instrument that read its data and the registration of its frame."""
    from fourrrr.compensation.calibrate import framed

    chosen.meta["uncertainty"] = {"test_points_sigma_mm_mm_rad": chosen.predict_sigma(points).tolist()}
    chosen.meta["source"] = source
    weights = framed(chosen, DEFAULT_INSTRUMENT if instrument is None else instrument, registration).save(path)
    log_unless_quiet(f"saved {path} (+ {Path(weights).name})", quiet)
    return path


def _story_table(
    errors: dict, measured: dict, unc: dict, points, desc: RobotDescription, lab: Any = None
) -> tuple[str, dict]:
    """Table V of every method on P1..P8 (true and as measured), per point, and the predictive σ;
    ``lab``: the errors are its instrument's tool point in its frame, and it read them."""
    label = {k: METHODS[k].table_label for k in errors}
    stats = {label[k]: metrics.error_stats(e) for k, e in errors.items()}
    # the paper's own Table V rows are its robot's: beside another robot's they would read as that robot's
    where = "" if lab is None else f" of the tool point in the frame of instrument {lab.instrument.name!r}"
    table = f"True pose errors{where} on the 8 held-out points P1..P8 (simulator truth):\n" + metrics.format_table_v(
        stats, before_key=label[BEFORE], paper=desc == DEFAULT_ROBOT
    )
    table += "\n\nPer held-out point (true errors):\n" + metrics.format_per_point(
        {label[k]: e for k, e in errors.items()}, points
    )
    mstats = {label[k]: metrics.error_stats(e) for k, e in measured.items()}
    reader = "the laser tracker measured them" if lab is None else f"instrument {lab.instrument.name!r} read them"
    table += f"\n\nSame, as {reader}:\n" + metrics.format_table_v(mstats, before_key=label[BEFORE], paper=False)
    for k, u in unc.items():
        table += (
            f"\n{label[k]}: predictive σ of the true error at P1..P8: "
            f"|xy| mean {np.mean(np.hypot(u[:, 0], u[:, 1])) * 1e3:.2f} µm, "
            + (
                "phi not read (a one-point instrument)"
                if np.isnan(u[:, 2]).all()
                else f"phi mean {np.degrees(np.mean(u[:, 2])):.5f}°"
            )
        )
    return table, stats


def training_line(comp: LearnedCompensator) -> str:
    """What a learned model's training chose and how its re-identification stopped, one line."""
    t = comp.meta.get("training", {})
    parts = []
    cv = t.get("cross_validation")
    if cv and "skipped" in cv:
        parts.append(f"cross-validation skipped: {cv['skipped']}")
    elif cv:
        curve = ", ".join(f"{c['candidate']} {c['rms_xy_um']:.1f}" for c in cv["curve"])
        why = f" ({cv['why']})" if cv.get("why") else ""
        parts.append(f"cross-validation (left-out RMS µm: {curve}) chose {cv['chosen']}{why}")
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
