"""``fourrrr evaluate``: the model-based baseline on a simulated robot, Table V on the held-out points."""

from __future__ import annotations

import argparse

from fourrrr.cli.args import add_robot_args, add_setup_args, lab_setup, robot_from_args
from fourrrr.console import counting_int
from fourrrr.measure.choices import plan_help
from fourrrr.measure.plans import PLANS


def add_evaluate(sub) -> None:
    p = sub.add_parser(
        "evaluate",
        help="the model-based baseline on a simulated robot: Table V on the held-out points",
        description="Measure the calibration plan, calibrate nominal / paper / ours / ours + IDW, "
        "and evaluate each on the robot's 8 held-out points and a dense grid (true errors).",
    )
    add_robot_args(p)
    p.add_argument("--plan", default="paper48", choices=PLANS, help=plan_help() + " (default: paper48)")
    p.add_argument(
        "--dense",
        type=counting_int(2, 1001),
        default=25,
        help="dense grid side over the calibration square (the paper's: 120 mm; default 25)",
    )
    add_setup_args(p)

    def run(args: argparse.Namespace) -> int:
        from fourrrr.compensation.registry import METHODS
        from fourrrr.evaluation.baseline import baseline_study, table
        from fourrrr.evaluation.metrics import format_per_point
        from fourrrr.measure import LaserTracker, plan, plan_approaches, test_points

        robot = robot_from_args(args)
        desc = robot.geometry.robot
        targets = plan(args.plan, robot=desc)
        approach = plan_approaches(args.plan, robot=desc)
        setup = lab_setup(args)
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
