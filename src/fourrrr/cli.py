"""The ``fourrrr`` command line. Each subcommand is one ``_add_<name>`` function that
registers its parser and a handler; all logic lives in the library modules."""

from __future__ import annotations

import argparse
import math
import os
import sys

from fourrrr.console import SEED, OneLineParser, counting_int, run_reporting_errors, user_errors
from fourrrr.errors import InputError
from fourrrr.measure.choices import plan_help
from fourrrr.measure.plans import PLANS
from fourrrr.robots.presets import BACKENDS, PRESETS

__all__ = ["build_parser", "counting_int", "main", "run_reporting_errors", "user_errors"]


def _description(args: argparse.Namespace):
    """The robot description ``--robot`` names (a shipped name or a TOML file; default the paper's)."""
    from fourrrr.model.description import load_robot

    return load_robot(args.robot)


def _robot_from_args(args: argparse.Namespace):
    """The simulated robot that the options of :func:`_add_robot_args` describe."""
    from fourrrr.robots.presets import make_robot

    return make_robot(
        args.preset,
        backend=args.backend,
        seed=args.seed,
        nongeometric=not args.no_nongeometric,
        robot_seed=args.robot_seed,
        robot=_description(args),
    )


def _add_robot_file_arg(p: argparse.ArgumentParser, what: str = "the robot") -> None:
    from fourrrr.model.description import PAPER_ROBOT, ROBOT_FILES

    p.add_argument(
        "--robot",
        default=None,
        metavar="FILE",
        help=f"{what}: a robot description file (TOML, SPEC §11) or a shipped robot "
        f"({', '.join(ROBOT_FILES)}; default: {PAPER_ROBOT}, the paper's 4RRR)",
    )


def _instrument(args: argparse.Namespace):
    """The instrument ``--instrument`` names (a shipped name or a TOML file; default the paper's tracker)."""
    from fourrrr.measure.instrument import load_instrument

    return load_instrument(getattr(args, "instrument", None))


def _add_instrument_arg(p: argparse.ArgumentParser, what: str) -> None:
    from fourrrr.measure.instrument import INSTRUMENT_FILES, PAPER_INSTRUMENT

    p.add_argument(
        "--instrument",
        default=None,
        metavar="FILE",
        help=f"{what}: an instrument file (TOML, SPEC §12) or a shipped instrument "
        f"({', '.join(INSTRUMENT_FILES)}; default: {PAPER_INSTRUMENT}, the paper's tracker in the base frame)",
    )


def _lab_setup(args: argparse.Namespace):
    """The simulated setup ``--instrument``, ``--setup-seed`` and ``--placement`` describe; None for the
    paper's tracker in the base frame (the commands' paths of today)."""
    from fourrrr.measure.setup import simulated_setup

    instrument = _instrument(args)
    if instrument.paper_layout and args.placement is None:
        return None
    return simulated_setup(instrument, args.setup_seed, args.placement)


def _inputs(args: argparse.Namespace, *paths) -> list:
    """The input files of a command: ``paths`` and the robot and instrument files it was given."""
    return [*paths, *(f for f in (args.robot, getattr(args, "instrument", None)) if f)]


def _add_robot_args(p: argparse.ArgumentParser) -> None:
    """Options shared by every command that builds a simulated robot."""
    _add_robot_file_arg(p, "the simulated robot's nominal geometry")
    p.add_argument(
        "--preset", default="paper", choices=PRESETS, help="robot preset: its errors, on --robot (default: paper)"
    )
    p.add_argument(
        "--robot-seed", type=SEED, default=None, help="draw robot N of the preset's kind instead of the embedded one"
    )
    p.add_argument("--seed", type=SEED, default=0, help="servo-noise and tracker-noise seed (default: 0)")
    p.add_argument(
        "--backend",
        default="pymunk",
        choices=BACKENDS,
        help="pymunk: rigid-body simulation (default); analytic: the compliant equilibrium",
    )
    p.add_argument("--no-nongeometric", action="store_true", help="switch every non-geometric error off")


# --- command sections: each helper edits only its own ----------------------------------
# (measure / repeatability / sensitivity / calibrate / compensate are added below)


def _add_setup_args(p: argparse.ArgumentParser) -> None:
    """``--instrument``, ``--setup-seed`` and ``--placement``: the simulated instrument and its setup."""
    _add_instrument_arg(p, "the simulated instrument")
    p.add_argument(
        "--setup-seed",
        type=SEED,
        default=0,
        help="draw the simulated instrument's setup N: an instrument-frame one 1.5-3 m away at any angle, "
        "every point 1-3 mm off its nominal mount (default: 0; the paper's tracker is always exact)",
    )
    p.add_argument(
        "--placement",
        metavar="THETA_DEG,TX_MM,TY_MM",
        default=None,
        help="put the instrument frame here instead (base -> instrument: turned THETA_DEG, the base origin at "
        "(TX_MM, TY_MM) in it)",
    )


def _add_measure(sub) -> None:
    """``fourrrr measure -o data.csv``: a measurement campaign to a SPEC §10 CSV."""
    p = sub.add_parser("measure", help="run a laser-tracker measurement campaign and write its CSV (SPEC §6, §10)")
    _add_robot_args(p)
    p.add_argument("-o", "--out", required=True, help="measurement CSV to write")
    p.add_argument(
        "--plan",
        default="paper48",
        choices=PLANS,
        help=plan_help() + " (default: paper48)",
    )
    p.add_argument("--no-return-home", action="store_true", help="go straight from pose to pose (no home move)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    _add_setup_args(p)

    def handler(args) -> int:
        from fourrrr.io.files import check_output
        from fourrrr.measure import LaserTracker, plan, plan_approaches, run_campaign, write_csv
        from fourrrr.measure.readings import run_instrument_campaign, write_readings_csv
        from fourrrr.measure.setup import SimulatedInstrument

        check_output(args.out, "measurement CSV", inputs=_inputs(args))
        setup = _lab_setup(args)
        robot = _robot_from_args(args)
        targets = plan(args.plan, robot=robot.geometry.robot)
        approach = plan_approaches(args.plan, robot=robot.geometry.robot)
        if approach is not None and args.no_return_home:
            raise InputError(f"--no-return-home: plan {args.plan!r} comes to every pose from a start of its own")
        home, progress = not args.no_return_home, not args.no_progress
        if setup is None:  # SPEC §10 files, as ever
            tracker = LaserTracker(seed=[args.seed, 1])  # a stream apart from the servo noise's
            m = run_campaign(robot, tracker, targets, return_home=home, progress=progress, approach_from=approach)
            write_csv(args.out, m)
            print(f"wrote {args.out}: {m.summary_line()}")
            return 0
        sim = SimulatedInstrument(setup, seed=[args.seed, 1])
        readings = run_instrument_campaign(
            robot, sim, targets, return_home=home, progress=progress, approach_from=approach
        )
        write_readings_csv(args.out, readings)
        print(f"wrote {args.out}: {len(readings)} poses read by instrument {setup.instrument.name!r}")
        print(f"simulated setup (the truth a lab does not know): {setup.text()}")
        return 0

    p.set_defaults(handler=handler)


def _add_repeatability(sub) -> None:
    """``fourrrr repeatability``: the ISO 9283 test of Table III (SPEC §7)."""
    p = sub.add_parser("repeatability", help="ISO 9283 pose repeatability, beside the paper's Table III (SPEC §7)")
    _add_robot_args(p)
    p.add_argument(
        "--cycles", type=counting_int(2, 10**6), default=30, help="cycles P6 -> P1 (default: 30, as the paper)"
    )
    p.add_argument(
        "--sensor",
        default="keyence",
        choices=("keyence", "tracker"),
        help="keyence: the paper's 0.025 µm displacement sensor (default); tracker: the AT901-B, or the "
        "instrument --instrument names",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    _add_setup_args(p)

    def handler(args) -> int:
        import dataclasses

        import numpy as np

        from fourrrr.evaluation.repeatability import iso9283, keyence_sensor
        from fourrrr.measure import LaserTracker
        from fourrrr.measure.setup import SimulatedInstrument
        from fourrrr.measure.tracker import PointReader

        robot = _robot_from_args(args)
        instrument = _instrument(args)
        sensor: PointReader
        setup = _lab_setup(args)
        if setup is not None and args.sensor != "tracker":
            raise InputError("--instrument is the sensor: give --sensor tracker with it")
        if setup is not None:  # the instrument's reading at the tool point, in its frame
            sensor = SimulatedInstrument(setup, seed=[args.seed, 1])
        elif args.sensor == "keyence":
            sensor = keyence_sensor(seed=[args.seed, 1])
        else:
            sensor = LaserTracker(seed=[args.seed, 1])
        result = iso9283(robot, sensor, cycles=args.cycles, progress=not args.no_progress)
        if setup is not None:  # the targets where the instrument sees them; an unread phi is not a repeatability
            phi = result.attained_phi_rad if instrument.n_points >= 2 else np.full_like(result.attained_phi_rad, np.nan)
            result = dataclasses.replace(result, points=setup.tool_points(result.points), attained_phi_rad=phi)
            print(f"simulated setup (the truth a lab does not know): {setup.text()}")
            print(f"read by instrument {instrument.name!r} at its point 1, in its frame")
        print(result.format_table(paper=setup is None))
        return 0

    p.set_defaults(handler=handler)


def _add_sensitivity(sub) -> None:
    """``fourrrr sensitivity -o DIR``: the paper's Fig. 5 and Fig. 6 GESI charts (SPEC §4)."""

    def handler(args: argparse.Namespace) -> int:
        from fourrrr.calibration.sensitivity import figures
        from fourrrr.io.files import check_output_folder
        from fourrrr.model.geometry import Geometry

        check_output_folder(args.out, "figure folder")
        nominal = Geometry.nominal(_description(args))
        results = figures(args.out, nominal, n_grid=args.grid, weighted=args.weighted)
        for key, res in results.items():
            print(f"[{key}] {args.out}/gesi_{key}.png")
            print(res.table())
            print()
        return 0

    p = sub.add_parser(
        "sensitivity", help="GESI error-sensitivity charts (paper Figs. 5-6)", description=_add_sensitivity.__doc__
    )
    p.add_argument("-o", "--out", required=True, help="directory for gesi_fig5.png and gesi_fig6.png")
    _add_robot_file_arg(p)
    p.add_argument(
        "--grid",
        type=counting_int(2, 1001),
        default=41,
        help="grid points per side over the robot's study square (the paper's: 160 mm; default 41)",
    )
    p.add_argument("--weighted", action="store_true", help="use the servo-weighted Je_W instead of the paper's Je")
    p.set_defaults(handler=handler)


def _add_calibrate(sub) -> None:
    from fourrrr.compensation.registry import DEFAULT_CALIBRATION, calibration_method_help, calibration_methods

    p = sub.add_parser(
        "calibrate",
        help="identify the geometry from a measurement CSV and write a compensator",
        description="Identify the 7n geometric errors (28 for the paper's 4RRR) from a SPEC §10 measurement "
        "CSV (a lab's or ours) of the robot --robot describes and write the compensator, which records "
        "that robot. Prints the identification report. Every row "
        "is first tested against the fit of the others; outlying rows are refused "
        "(exit 2, named) unless --drop-outliers.",
    )
    p.add_argument("csv", help="measurement CSV (SPEC §10)")
    _add_robot_file_arg(p, "the robot the CSV was measured on")
    _add_instrument_arg(p, "the instrument that read the CSV")
    p.add_argument(
        "--method",
        default=DEFAULT_CALIBRATION,
        choices=calibration_methods(),
        help=calibration_method_help() + f" (default: {DEFAULT_CALIBRATION})",
    )
    p.add_argument("-o", "--out", required=True, help="compensator file to write (JSON)")
    p.add_argument(
        "--drop-outliers",
        action="store_true",
        help="leave out the rows that disagree with the fit of the others and say which (default: "
        "refuse the file, naming those rows)",
    )

    def run(args: argparse.Namespace) -> int:
        from fourrrr.calibration import COMPENSATION_METHODS, CalibrationError
        from fourrrr.calibration.registration import sigma_against_repeats
        from fourrrr.compensation.calibrate import calibrate, framed, registered_measurements
        from fourrrr.compensation.registry import METHODS, FitContext
        from fourrrr.io.files import check_output
        from fourrrr.measure.readings import read_readings_csv
        from fourrrr.model.geometry import Geometry

        desc = _description(args)
        instrument = _instrument(args)
        check_output(args.out, "compensator file", inputs=_inputs(args, args.csv))
        readings = read_readings_csv(args.csv, robot=desc, instrument=instrument)
        try:
            m, registration = registered_measurements(readings, Geometry.nominal(desc))
        except CalibrationError as exc:
            raise exc.in_file(args.csv, "nothing written") from None
        if registration is not None:
            print(registration.report() + "\n")
        sigma_line = sigma_against_repeats(instrument, m.repeatability())
        if sigma_line:
            print(sigma_line + "\n")
        if args.method not in COMPENSATION_METHODS:  # a registered method: its own fit, no identification report
            method = METHODS[args.method]
            if method.fit is None:
                raise InputError(f"--method {args.method}: this method is not fitted from a campaign")
            try:
                fitted = method.fit(FitContext(m, robot=desc))
            except CalibrationError as exc:
                raise exc.in_file(args.csv, "nothing written") from None
            if fitted is None:
                raise InputError(f"--method {args.method}: its fit gave no compensator for {args.csv}")
            framed(fitted, instrument, registration).save(args.out)
            print(f"fitted {method.label} on {len(m.targets)} poses\nwrote {args.method} compensator to {args.out}")
            return 0
        try:  # too few poses (calibration.minimum_poses), outlying rows, a fit that does not converge
            comp = calibrate(
                m.targets,
                m.alpha_cmd,
                m.measured_poses,
                args.method,
                Geometry.nominal(desc),
                drop_outliers=args.drop_outliers,
                points=(m.m1, m.m2) if registration is None else None,
                sigma=m.sigma,
            )
        except CalibrationError as exc:
            raise exc.in_file(args.csv, "nothing written") from None
        assert comp.identification is not None  # calibrate builds it with its identification
        print(comp.identification.report(m.targets))
        from fourrrr.calibration import approach_statement

        print(approach_statement(m.targets, m.alpha_cmd, m.approach_cmd))
        framed(comp, instrument, registration).save(args.out)
        print(f"\nwrote {args.method} compensator to {args.out}")
        return 0

    p.set_defaults(handler=run)


def _add_compensate(sub) -> None:
    p = sub.add_parser(
        "compensate",
        help="joint commands for target poses from a saved compensator",
        description="Read targets (x_mm,y_mm,phi_deg), write the SPEC §10 commands CSV.",
    )
    p.add_argument("--model", required=True, help="compensator file (from calibrate or training)")
    p.add_argument("--targets", required=True, help="targets CSV: x_mm,y_mm,phi_deg")
    p.add_argument("-o", "--out", required=True, help="commands CSV to write")
    p.add_argument(
        "--sigma",
        metavar="CSV",
        help="also write the predictive σ of the true pose error per target (learned models): "
        "x_mm,y_mm,phi_deg,sigma_x_mm,sigma_y_mm,sigma_phi_deg,learned_weight",
    )
    _add_robot_file_arg(p, "refuse a model calibrated for another robot than this one")
    _add_instrument_arg(p, "refuse a model calibrated with another instrument than this one")
    p.add_argument(
        "--targets-frame",
        choices=("instrument", "base"),
        default="instrument",
        help="instrument: the targets are in the frame of the instrument the model was calibrated with (its "
        "point 1 and the platform's orientation there; default); base: in the robot's base frame",
    )
    p.add_argument(
        "--approach",
        choices=("home", "previous"),
        default=None,
        help="where the robot comes from to each target: home (it returns home before every move, as a "
        "calibration campaign does) or previous (the file's rows in order, row 1 from home). A model with a "
        "backlash term, and an RL policy, command by it; default: home, an RL policy's previous",
    )

    def run(args: argparse.Namespace) -> int:
        from fourrrr.compensation import load_compensator, model_files
        from fourrrr.compensation.framed import FramedCompensator
        from fourrrr.io.files import check_output
        from fourrrr.measure import read_targets_csv, write_commands_csv
        from fourrrr.model.kinematics import WorkspaceError

        inputs = _inputs(args, args.targets, *model_files(args.model))
        check_output(args.out, "commands CSV", inputs=inputs)
        if args.sigma is not None:
            if os.path.abspath(args.sigma) == os.path.abspath(args.out):
                raise InputError(f"--sigma {args.sigma!r} is the commands CSV --out; give it its own file")
            check_output(args.sigma, "sigma CSV", inputs=inputs)
        comp = load_compensator(
            args.model,
            robot=None if args.robot is None else _description(args),
            instrument=None if args.instrument is None else _instrument(args),
        )
        base_frame = args.targets_frame == "base"
        inner = comp
        if isinstance(comp, FramedCompensator):
            print(comp.frame_line(args.targets_frame))
            inner = comp.inner
        if args.sigma is not None and not hasattr(
            comp.inner if isinstance(comp, FramedCompensator) else comp, "predict_sigma"
        ):
            raise InputError(
                f"--sigma: a {comp.kind} model carries no predictive uncertainty (a residual-mlp model does); nothing written"
            )
        to_base = comp.to_base if isinstance(comp, FramedCompensator) and not base_frame else None
        targets = read_targets_csv(args.targets, robot=comp.robot, to_base=to_base)
        try:
            base_targets = comp.to_base(targets, args.targets_frame) if isinstance(comp, FramedCompensator) else targets
            line, alpha = _approach_commands(inner, base_targets, args.approach)
            print(line)
        except WorkspaceError as exc:
            if exc.index is None:
                raise
            x, y, phi = targets[exc.index]
            raise WorkspaceError(
                f"{args.targets}: row {exc.index + 1} (x_mm={x:g}, y_mm={y:g}, phi_deg={math.degrees(phi):g}) is out "
                f"of reach of chain {exc.chain} of robot {comp.robot.name!r}; nothing written",
                chain=exc.chain,
                index=exc.index,
            ) from None
        sigma_text = None if args.sigma is None else _sigma_csv(comp, base_targets, targets, args.approach or "home")
        write_commands_csv(args.out, base_targets, alpha)  # the poses sent to the controller: base frame (SPEC §10)
        print(f"wrote {targets.shape[0]} commands ({comp.kind}) to {args.out}")
        if sigma_text is not None:
            from fourrrr.io.files import atomic_write_text

            atomic_write_text(args.sigma, sigma_text)
            print(f"wrote the predictive σ of {targets.shape[0]} targets to {args.sigma}")
        return 0

    p.set_defaults(handler=run)


def _approach_commands(comp, targets, approach: str | None):
    """(the line saying how ``comp`` takes the approach, its commands (m, n) [rad] for base-frame
    targets (m, 3) approached as ``approach`` says: None is home, or an RL policy's row order)."""
    import numpy as np

    if hasattr(comp, "approach_line"):  # a learned model: its backlash term, if chosen, reads the approach
        a = approach or "home"
        return comp.approach_line(a), comp.command(targets, approach=a)
    if hasattr(comp, "command_from"):  # an RL policy observes the previous target
        if approach == "home":
            line = "approach: every target from home (the policy is told so, as the robot returns home)"
            return line, comp.command_from(targets, np.zeros_like(targets))
        return "approach: each row from the previous row (row 1 from home), as the policy is told", comp.command(
            targets
        )
    return f"approach: a {comp.kind} model does not depend on it", comp.command(targets)


def _sigma_csv(comp, base_targets, targets, approach: str = "home") -> str:
    """The ``compensate --sigma`` table: per target (as the file gives it) its σ per DOF and the learned
    model's weight, both at its base-frame pose ``base_targets``; a framed model's σ is its frame's (a
    one-point instrument's φ: NaN, ``FramedCompensator.predict_sigma``)."""
    import numpy as np

    from fourrrr.compensation.framed import FramedCompensator

    framed = isinstance(comp, FramedCompensator)
    kw = {"approach": approach} if getattr(comp, "direction_dependent", False) else {}  # the moves it commands
    sigma = comp.predict_sigma(base_targets, frame="base", **kw) if framed else comp.predict_sigma(base_targets, **kw)
    w = np.ones(len(targets)) if comp.domain is None else comp.domain.weight(base_targets)
    lines = ["x_mm,y_mm,phi_deg,sigma_x_mm,sigma_y_mm,sigma_phi_deg,learned_weight"]
    for t, s, wi in zip(targets, sigma, w, strict=True):
        lines.append(
            # the targets as Python floats' repr (exact round trip; a numpy scalar's repr is "np.float64(...)")
            f"{float(t[0])!r},{float(t[1])!r},{math.degrees(t[2])!r},"
            f"{s[0]:.6e},{s[1]:.6e},{math.degrees(s[2]):.6e},{wi:.6f}"
        )
    return "\n".join(lines) + "\n"


def _add_evaluate(sub) -> None:
    p = sub.add_parser(
        "evaluate",
        help="the model-based baseline on a simulated robot: Table V on the held-out points",
        description="Measure the calibration plan, calibrate nominal / paper / ours / ours + IDW, "
        "and evaluate each on the robot's 8 held-out points and a dense grid (true errors).",
    )
    _add_robot_args(p)
    p.add_argument("--plan", default="paper48", choices=PLANS, help=plan_help() + " (default: paper48)")
    p.add_argument(
        "--dense",
        type=counting_int(2, 1001),
        default=25,
        help="dense grid side over the calibration square (the paper's: 120 mm; default 25)",
    )
    _add_setup_args(p)

    def run(args: argparse.Namespace) -> int:
        from fourrrr.compensation.registry import METHODS
        from fourrrr.evaluation.baseline import baseline_study, table
        from fourrrr.evaluation.metrics import format_per_point
        from fourrrr.measure import LaserTracker, plan, plan_approaches, test_points

        robot = _robot_from_args(args)
        desc = robot.geometry.robot
        targets = plan(args.plan, robot=desc)
        approach = plan_approaches(args.plan, robot=desc)
        setup = _lab_setup(args)
        if setup is None:
            study = baseline_study(
                robot, LaserTracker(seed=[args.seed, 1]), targets, args.dense, progress=True, approach_from=approach
            )
            frame = "true errors"
        else:
            from fourrrr.evaluation.instrument_study import instrument_study

            print(f"simulated setup (the truth a lab does not know): {setup.text()}")
            study = instrument_study(robot, setup, targets, args.dense, seed=args.seed, approach_from=approach)
            print(study["registration"].report() + "\n")
            frame = f"true tool-point errors in the frame of instrument {setup.instrument.name!r}"
        print(f"Held-out points P1..P8 ({desc.name}, {args.preset}, {args.backend}, plan {args.plan}, {frame}):")
        from fourrrr.model.description import paper_robot

        print(table(study["held_out"], paper=desc == paper_robot()))
        print("\nPer held-out point (true errors):")
        print(format_per_point({METHODS[k].label: e.errors for k, e in study["held_out"].items()}, test_points(desc)))
        side = 2 * desc.workspace.calibration_half_width_mm
        print(f"\nDense {args.dense}x{args.dense} grid over the {side:g} mm calibration square:")
        print(table(study["dense"], paper=desc == paper_robot()))
        return 0

    p.set_defaults(handler=run)


def _add_report(sub) -> None:
    from fourrrr.studies import report, report_cli

    p = sub.add_parser(
        "report",
        help="comparison report: the paper's tables and figures, every method, many robots",
        description=report.__doc__.split("\n\n")[0],
    )
    report_cli.add_arguments(p)
    p.set_defaults(handler=report_cli.run)


#: Commands whose options are a config dataclass (console.parse_config): name -> (module, help).
TRAINING_COMMANDS: dict[str, tuple[str, str]] = {
    "train-residual": (
        "fourrrr.studies.train_residual",
        "the main job: measure, calibrate, train the residual MLP, Table V (= training/train_residual.py)",
    ),
    "train-rl": ("fourrrr.rl.train_cli", "RL fine-tuning on top of the residual MLP (= training/train_rl.py)"),
}


def _add_training(sub) -> None:
    for name, (_, help_text) in TRAINING_COMMANDS.items():
        sub.add_parser(name, help=help_text, add_help=False)  # its options: fourrrr NAME --help


#: Each subcommand's ``_add_<name>``, in the order ``fourrrr --help`` lists them.
SUBCOMMANDS = (
    _add_calibrate,
    _add_compensate,
    _add_evaluate,
    _add_measure,
    _add_repeatability,
    _add_report,
    _add_sensitivity,
    _add_training,
)


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="fourrrr",
        description="Calibration testbed for planar n-RRR parallel positioners (default: the paper's 4RRR).",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for add in SUBCOMMANDS:
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] in TRAINING_COMMANDS:
        import importlib

        module = importlib.import_module(TRAINING_COMMANDS[argv[0]][0])
        return int(module.cli(argv[1:], prog=f"fourrrr {argv[0]}"))
    parser = build_parser()
    args = parser.parse_args(argv)
    return run_reporting_errors(f"fourrrr {args.command}", args.handler, args)


if __name__ == "__main__":
    sys.exit(main())
