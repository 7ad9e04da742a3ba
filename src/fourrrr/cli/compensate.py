"""``fourrrr compensate``: joint commands (and their predictive σ) for target poses from a saved
compensator."""

from __future__ import annotations

import argparse
import math
import os

from fourrrr.cli.args import (
    add_instrument_arg,
    add_robot_file_arg,
    input_files,
    instrument_from_args,
    robot_description,
)
from fourrrr.errors import InputError


def add_compensate(sub) -> None:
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
    add_robot_file_arg(p, "refuse a model calibrated for another robot than this one")
    add_instrument_arg(p, "refuse a model calibrated with another instrument than this one")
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

        inputs = input_files(args, args.targets, *model_files(args.model))
        check_output(args.out, "commands CSV", inputs=inputs)
        if args.sigma is not None:
            if os.path.abspath(args.sigma) == os.path.abspath(args.out):
                raise InputError(f"--sigma {args.sigma!r} is the commands CSV --out; give it its own file")
            check_output(args.sigma, "sigma CSV", inputs=inputs)
        comp = load_compensator(
            args.model,
            robot=None if args.robot is None else robot_description(args),
            instrument=None if args.instrument is None else instrument_from_args(args),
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
