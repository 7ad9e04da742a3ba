"""Accuracy against the floor: every fitted method, the fit floor and the oracle, scored alike.

For each robot of a preset, noise seed and plan (or Halton budget, :func:`story.budget_plan`) the
study runs the campaign as :func:`story.run_story` does, fits every method of the registry
(:func:`story.fit_all`, default hyper-parameters), the fit floor (the robot's true model class
fitted to the same measurements, :func:`evaluation.floor.fit_floor`) and the oracle (true geometry
and transmission, :func:`evaluation.floor.oracle_compensator`), and scores each
(:func:`evaluation.floor.score`) on the held-out points P1..P8 (``repeats`` moves each, paired
noise) and on the dense grid (the calibration square at 10 mm), with the bias part of each (the
same commands on the noise-free robot). Where a compensator predicts a sigma, its coverage of the
true dense-grid error is recorded. ``docs/accuracy.md`` describes the method.

    python -m fourrrr.studies.accuracy --robots 10 --plan paper48 --out runs/accuracy
    python -m fourrrr.studies.accuracy --robots 5 --budgets 48 100 200 400 1600 --out runs/curve
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Annotated, Any, cast

import numpy as np
import numpy.typing as npt

from fourrrr.compensation.residual_mlp import HYPERPARAMETERS, Hyperparameters
from fourrrr.console import Option, bar_disabled, parse_config
from fourrrr.errors import InputError
from fourrrr.measure.instrument import DEFAULT_INSTRUMENT, Instrument, load_instrument
from fourrrr.model.description import DEFAULT_ROBOT, RobotDescription, expect_robot, load_robot
from fourrrr.studies.accuracy_summary import FLOOR, ORACLE, format_table, summary_record

LABELS = {FLOOR: "floor (true model class, fitted)", ORACLE: "oracle (true geometry + transmission)"}
SIGMA_METHODS = ("predict_sigma", "predict_std")  # a compensator's predictive sigma, first found is used
RESULT_VERSION = 1


def plain_json(x: Any) -> Any:
    """JSON-ready: arrays to nested lists, NaN to None (strict JSON)."""
    if isinstance(x, dict):
        return {str(k): plain_json(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [plain_json(v) for v in x]
    if isinstance(x, np.ndarray):
        return plain_json(x.tolist())
    if isinstance(x, (np.floating, float)):
        return None if not math.isfinite(float(x)) else float(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def _sigma(comp: Any, targets: npt.NDArray[np.float64]) -> tuple[str, npt.NDArray[np.float64]] | None:
    for name in SIGMA_METHODS:
        f = getattr(comp, name, None)
        if callable(f):
            return name, np.asarray(f(targets), dtype=np.float64).reshape(-1, 3)
    return None


def _domain_weight(comp: Any, targets: npt.NDArray[np.float64]) -> npt.NDArray[np.float64] | None:
    domain = getattr(comp, "domain", None)
    weight = getattr(domain, "weight", None)
    return None if not callable(weight) else np.asarray(weight(targets), dtype=np.float64)


def method_record(comp: Any, held, dense) -> dict:
    """The figures of one compensator: RMS |δxy| [µm] and the raw errors [mm, mm, rad]."""
    from fourrrr.evaluation.floor import coverage

    rec: dict[str, Any] = {
        "held_single_um": held.rms_um("single"),
        "held_repeats_um": held.rms_um("repeats"),
        "held_bias_um": held.rms_um("bias"),
        "dense_um": dense.rms_um("single"),
        "dense_bias_um": dense.rms_um("bias"),
        "held_failed": held.n_failed,
        "dense_failed": dense.n_failed,
        "held_errors": held.errors,
        "held_bias": held.bias,
        "dense_errors": dense.errors[0],
        "dense_bias": dense.bias,
    }
    cv = getattr(comp, "meta", {}).get("training", {}).get("cross_validation")
    if cv and "chosen" in cv:  # what the learned model's cross-validation chose, for the record
        rec["cv_chosen"] = cv["chosen"]
    sig = _sigma(comp, dense.targets)
    if sig is not None:
        weight = _domain_weight(comp, dense.targets)
        rec["sigma_source"] = sig[0]
        rec["dense_sigma"] = sig[1]
        rec["coverage"] = coverage(dense.errors[0], sig[1])
        if weight is not None:
            rec["dense_domain_weight"] = weight
            inside = weight >= 1.0
            rec["coverage_inside"] = coverage(dense.errors[0][inside], sig[1][inside])
    return rec


def run_case(
    robot_seed: int,
    noise_seed: int,
    setting: str | int,
    *,
    desc: RobotDescription,
    preset: str,
    backend: str,
    repeats: int,
    training: dict[str, Any],
    instrument: Instrument | None = None,
    setup_seed: int = 0,
) -> dict:
    """One robot, noise seed and plan (a name) or Halton budget (an int): every method scored. With
    ``instrument`` (not the paper's tracker) the campaign is read by it in a setup drawn from
    ``[setup_seed, robot_seed]``, every method (the floor too) is fitted through the registration,
    and every score is the true tool pose's error in the instrument's frame."""
    from fourrrr.calibration import GEOMETRIC_METHOD
    from fourrrr.compensation.residual_mlp import MLPTrainConfig
    from fourrrr.evaluation.floor import dense_targets, fit_floor, noise_free_copy, oracle_compensator, score
    from fourrrr.evaluation.instrument_study import simulated_lab
    from fourrrr.measure import LaserTracker, plan_approaches, run_campaign, test_points
    from fourrrr.measure import plan as named_plan
    from fourrrr.rl.evaluation import target_only_floor
    from fourrrr.robots.presets import make_robot
    from fourrrr.studies import story

    t0 = time.perf_counter()
    sim = make_robot(preset, backend=backend, seed=noise_seed, robot_seed=robot_seed, robot=desc)
    targets = story.budget_plan(setting, noise_seed, desc) if isinstance(setting, int) else named_plan(setting, desc)
    approach = None if isinstance(setting, int) else plan_approaches(setting, desc)
    lab = simulated_lab(instrument, setup_seed, robot_seed)  # None: the paper's tracker, base frame
    if lab is None:
        tracker = LaserTracker(seed=[noise_seed, 1])
        m, registration = run_campaign(sim, tracker, targets, progress=False, approach_from=approach), None
    else:
        m, registration = lab.campaign(sim, targets, [noise_seed, 1], approach_from=approach)
    cfg = {**training, "seed": noise_seed, "progress": False}
    comps: dict[str, Any] = dict(
        story.fit_all(m, MLPTrainConfig(variant="structured", **cfg), MLPTrainConfig(variant="pose", **cfg), robot=desc)
    )
    geometric = getattr(comps.get(GEOMETRIC_METHOD), "geometry", None)
    if geometric is None:
        raise InputError(f"the registry fitted no {GEOMETRIC_METHOD!r} method: the floor has no start")
    comps[FLOOR] = fit_floor(
        geometric, m.alpha_cmd, m.measured_poses, sim.nongeometric, getattr(m, "approach_cmd", None), noise=m.sigma
    )
    floor_fit = comps[FLOOR].reidentification
    if lab is not None:  # asked for each base pose's place in the instrument's frame, through the registration
        comps = {k: lab.framed(c, registration, SIGMA_METHODS) for k, c in comps.items()}
    comps[ORACLE] = oracle_compensator(sim)  # the truth: commands the base poses themselves
    t_fit = time.perf_counter() - t0
    quiet = noise_free_copy(sim)
    held_pts, grid = test_points(desc), dense_targets(desc)
    methods = {}
    frame = None if lab is None else lab.setup  # scored in the instrument's frame, as the lab scores
    for k, comp in comps.items():
        held = score(sim, comp, held_pts, noise_seed, repeats, noise_free=quiet, frame=frame)
        dense = score(sim, comp, grid, noise_seed, 1, noise_free=quiet, frame=frame)
        methods[k] = method_record(comp, held, dense)
    oracle_held = np.asarray(methods[ORACLE]["held_errors"])
    point = np.tile(np.arange(len(held_pts)), repeats)
    reid = floor_fit
    return {
        "robot_seed": robot_seed,
        "noise_seed": noise_seed,
        "setting": setting,
        "n_poses": len(targets),
        "methods": methods,
        "oracle_target_only_um": target_only_floor(oracle_held.reshape(-1, 3), point)["pos_rms_um"]
        if repeats > 1
        else math.nan,
        "floor_fit": {
            "iterations": reid.iterations,
            "fit_rms": reid.fit_rms,
            "stop": getattr(reid, "stop", ""),
            "coef": reid.coef,
        },
        "fit_s": t_fit,
        "wall_s": time.perf_counter() - t0,
    }


def accuracy_study(
    robots: Iterable[int] = range(10),
    noise_seeds: Sequence[int] = (0,),
    plans: Sequence[str] = ("paper48",),
    budgets: Sequence[int] | None = None,
    repeats: int = 10,
    *,
    robot: RobotDescription = DEFAULT_ROBOT,
    preset: str = "paper",
    backend: str = "pymunk",
    training: dict[str, Any] | None = None,
    out_json: str | Path | None = None,
    progress: bool = True,
    instrument: Instrument | None = None,
    setup_seed: int = 0,
) -> dict:
    """The study (module doc): one case per (robot seed, noise seed, plan or budget). ``instrument``:
    a lab's instrument reads every campaign, in a setup drawn per robot (:func:`run_case`).

    budgets: Halton budgets [poses] (48: the paper's grid) instead of ``plans`` (the learning curve).
    training: hyper-parameters of the learned methods (default: ``Hyperparameters()``). out_json:
    written atomically after every case. Returns ``{"config", "labels", "runs": [case dicts]}``
    (arrays as numpy); :func:`format_table` summarises it.
    """
    from tqdm import tqdm

    from fourrrr.compensation import METHODS

    desc = expect_robot(robot, "accuracy_study")
    if repeats < 1:
        raise InputError(f"repeats must be >= 1, got {repeats}")
    settings: list[str | int] = [int(b) for b in budgets] if budgets is not None else [str(p) for p in plans]
    if not settings:
        raise InputError("give at least one plan or budget")
    train = asdict(Hyperparameters()) if training is None else {**asdict(Hyperparameters()), **training}
    cases = [(r, s, p) for p in settings for r in robots for s in noise_seeds]
    result: dict[str, Any] = {
        "version": RESULT_VERSION,
        "config": {
            "robot": desc.name,
            "preset": preset,
            "backend": backend,
            "robots": sorted({r for r, _, _ in cases}),
            "noise_seeds": list(noise_seeds),
            "mode": "budgets" if budgets is not None else "plans",
            "settings": settings,
            "repeats": repeats,
            "training": train,
            **(
                {}
                if instrument is None or instrument == DEFAULT_INSTRUMENT
                else {"instrument": instrument.name, "instrument_sha256": instrument.sha256, "setup_seed": setup_seed}
            ),
        },
        "labels": {**{k: m.label for k, m in METHODS.items()}, **LABELS},
        "runs": [],
    }
    t0 = time.perf_counter()
    for r, s, p in tqdm(cases, desc="accuracy", unit="case", file=sys.stderr, disable=bar_disabled(progress)):
        result["runs"].append(
            run_case(
                r,
                s,
                p,
                desc=desc,
                preset=preset,
                backend=backend,
                repeats=repeats,
                training=train,
                instrument=instrument,
                setup_seed=setup_seed,
            )
        )
        result["wall_s"] = time.perf_counter() - t0
        if out_json is not None:
            write_result(result, out_json)
    return result


def write_result(result: dict, path: str | Path) -> Path:
    """The result as strict JSON (NaN as null), written atomically."""
    from fourrrr.io.files import atomic_write_text

    return atomic_write_text(
        path, json.dumps(plain_json(result), indent=None, separators=(",", ":")), "accuracy result"
    )


def write_summary(result: dict, path: str | Path) -> Path:
    """:func:`accuracy_summary.summary_record` of the result as strict, indented JSON, written atomically."""
    from fourrrr.io.files import atomic_write_text

    return atomic_write_text(path, json.dumps(plain_json(summary_record(result)), indent=1) + "\n", "accuracy summary")


def read_result(path: str | Path) -> dict:
    """A result written by :func:`write_result` (nulls back to NaN in the summary figures)."""
    from fourrrr.io.files import read_json_file

    return cast(dict, read_json_file(path, "accuracy study result"))


# --- command line -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Args(Hyperparameters):  # epochs, ensemble, hidden, harmonics, lr, weight_decay of the learned methods
    robots: int = 10
    """robots robot_seed = first_robot .. first_robot + robots - 1 of the preset's kind"""
    first_robot: int = 0
    """the first robot seed"""
    noise_seeds: tuple[int, ...] = (0,)
    """servo-, tracker- and initialisation-noise seeds; every robot is run with each"""
    plan: tuple[str, ...] = ("paper48",)
    """named calibration plans, names of measure.PLANS (ignored with --budgets)"""
    budgets: tuple[int, ...] | None = None
    """Halton budgets [poses] instead of --plan (48: the paper's grid): the learning curve"""
    repeats: int = 10
    """moves per held-out point (paired noise streams)"""
    robot: str | None = None
    """robot description: a shipped name or a .toml file; default the paper's 4RRR"""
    preset: str = "paper"
    """robot preset to simulate, a name of robots.PRESETS"""
    backend: str = "pymunk"
    """simulator, a name of robots.BACKENDS: pymunk rigid-body simulation or the analytic compliant equilibrium"""
    out: Annotated[str, Option(aliases=("-o",))] = "accuracy"
    """output folder: accuracy.json, accuracy.md and the figures (PNG, data JSON beside each)"""
    progress: bool = True
    """show a progress bar on stderr"""
    instrument: str | None = None
    """read every campaign with this instrument (a shipped name or a .toml file, SPEC §12) in a setup drawn
    per robot (1.5-3 m away at any angle, its points 1-3 mm off their mounts), and score every method at the
    tool point in its frame; default the paper's tracker in the base frame"""
    setup_seed: int = 0
    """the seed of the instruments' drawn setups (robot k's: [setup_seed, k])"""


def main(args: Args) -> int:
    from fourrrr.io.files import atomic_write_text, check_output_folder
    from fourrrr.measure.choices import check_choices
    from fourrrr.studies import accuracy_figures

    check_choices(args)  # --plan (a tuple of names), --preset, --backend against their registries
    robot = load_robot(args.robot)  # the one resolution of --robot, before any work
    instrument = load_instrument(args.instrument)  # and of --instrument
    if args.setup_seed < 0:
        raise InputError(f"--setup-seed is {args.setup_seed}, must be a non-negative integer")
    for name in ("robots", "first_robot", "repeats"):
        if getattr(args, name) < (1 if name != "first_robot" else 0):
            raise InputError(f"--{name.replace('_', '-')} is {getattr(args, name)}, too small")
    out = check_output_folder(args.out, "accuracy study folder")
    a = asdict(args)
    result = accuracy_study(
        range(args.first_robot, args.first_robot + args.robots),
        args.noise_seeds,
        args.plan,
        args.budgets,
        args.repeats,
        robot=robot,
        preset=args.preset,
        backend=args.backend,
        training={k: a[k] for k in HYPERPARAMETERS},
        out_json=out / "accuracy.json",
        progress=args.progress,
        instrument=instrument,
        setup_seed=args.setup_seed,
    )
    table = format_table(result)
    atomic_write_text(out / "accuracy.md", table + "\n", "accuracy table")
    write_summary(result, out / "accuracy_summary.json")
    written = accuracy_figures.write_figures(result, out)
    print(table)
    files = [out / "accuracy.json", out / "accuracy.md", out / "accuracy_summary.json", *written]
    print("wrote " + ", ".join(str(p) for p in files))
    return 0


def cli(argv: list[str] | None = None, prog: str = "python -m fourrrr.studies.accuracy") -> int:
    """Parse ``argv`` into :class:`Args` and run :func:`main`; bad input is one line and exit code 2."""
    from fourrrr.console import run_reporting_errors
    from fourrrr.measure.choices import choices_text

    description = f"The accuracy study against the fit floor.\n\n{choices_text()}"
    return run_reporting_errors(prog, main, parse_config(Args, argv, prog, description))


if __name__ == "__main__":
    sys.exit(cli())
