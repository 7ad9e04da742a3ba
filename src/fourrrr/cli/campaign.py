"""``fourrrr measure``, ``repeatability`` and ``sensitivity``: a campaign to its CSV, the ISO 9283
test, the GESI charts."""

from __future__ import annotations

import argparse

from fourrrr.cli.args import (
    add_robot_args,
    add_robot_file_arg,
    add_setup_args,
    input_files,
    instrument_from_args,
    lab_setup,
    robot_description,
    robot_from_args,
)
from fourrrr.console import counting_int
from fourrrr.errors import InputError
from fourrrr.measure.choices import plan_help
from fourrrr.measure.plans import PLANS


def add_measure(sub) -> None:
    """``fourrrr measure -o data.csv``: a measurement campaign to a SPEC §10 CSV."""
    p = sub.add_parser("measure", help="run a laser-tracker measurement campaign and write its CSV (SPEC §6, §10)")
    add_robot_args(p)
    p.add_argument("-o", "--out", required=True, help="measurement CSV to write")
    p.add_argument(
        "--plan",
        default="paper48",
        choices=PLANS,
        help=plan_help() + " (default: paper48)",
    )
    p.add_argument("--no-return-home", action="store_true", help="go straight from pose to pose (no home move)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    add_setup_args(p)

    def handler(args) -> int:
        from fourrrr.io.files import check_output
        from fourrrr.measure import LaserTracker, plan, plan_approaches, run_campaign, write_csv
        from fourrrr.measure.readings import run_instrument_campaign, write_readings_csv
        from fourrrr.measure.setup import SimulatedInstrument

        check_output(args.out, "measurement CSV", inputs=input_files(args))
        setup = lab_setup(args)
        robot = robot_from_args(args)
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


def add_repeatability(sub) -> None:
    """``fourrrr repeatability``: the ISO 9283 test of Table III (SPEC §7)."""
    p = sub.add_parser("repeatability", help="ISO 9283 pose repeatability, beside the paper's Table III (SPEC §7)")
    add_robot_args(p)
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
    add_setup_args(p)

    def handler(args) -> int:
        import dataclasses

        import numpy as np

        from fourrrr.evaluation.repeatability import iso9283, keyence_sensor
        from fourrrr.measure import LaserTracker
        from fourrrr.measure.setup import SimulatedInstrument
        from fourrrr.measure.tracker import PointReader

        robot = robot_from_args(args)
        instrument = instrument_from_args(args)
        sensor: PointReader
        setup = lab_setup(args)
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


def add_sensitivity(sub) -> None:
    """``fourrrr sensitivity -o DIR``: the paper's Fig. 5 and Fig. 6 GESI charts (SPEC §4)."""

    def handler(args: argparse.Namespace) -> int:
        from fourrrr.calibration.sensitivity import figures
        from fourrrr.io.files import check_output_folder
        from fourrrr.model.geometry import Geometry

        check_output_folder(args.out, "figure folder")
        nominal = Geometry.nominal(robot_description(args))
        results = figures(args.out, nominal, n_grid=args.grid, weighted=args.weighted)
        for key, res in results.items():
            print(f"[{key}] {args.out}/gesi_{key}.png")
            print(res.table())
            print()
        return 0

    p = sub.add_parser(
        "sensitivity", help="GESI error-sensitivity charts (paper Figs. 5-6)", description=add_sensitivity.__doc__
    )
    p.add_argument("-o", "--out", required=True, help="directory for gesi_fig5.png and gesi_fig6.png")
    add_robot_file_arg(p)
    p.add_argument(
        "--grid",
        type=counting_int(2, 1001),
        default=41,
        help="grid points per side over the robot's study square (the paper's: 160 mm; default 41)",
    )
    p.add_argument("--weighted", action="store_true", help="use the servo-weighted Je_W instead of the paper's Je")
    p.set_defaults(handler=handler)
