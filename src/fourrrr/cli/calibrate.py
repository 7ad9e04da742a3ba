"""``fourrrr calibrate``: identify the geometry from a measurement CSV and write a compensator."""

from __future__ import annotations

import argparse

from fourrrr.cli.args import (
    add_instrument_arg,
    add_robot_file_arg,
    input_files,
    instrument_from_args,
    robot_description,
)
from fourrrr.errors import InputError


def add_calibrate(sub) -> None:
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
    add_robot_file_arg(p, "the robot the CSV was measured on")
    add_instrument_arg(p, "the instrument that read the CSV")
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

        desc = robot_description(args)
        instrument = instrument_from_args(args)
        check_output(args.out, "compensator file", inputs=input_files(args, args.csv))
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
