"""What an instrument's own frame costs (issue 25, docs/instrument.md): every model-based method on the
same robot, measured (a) by the paper's tracker in the base frame with exact mounts and (b) by a lab's
instrument metres away at any angle, its points mm off their nominal mounts; the true tool-point error
at P1..P8 in the frame the targets were given in.

    python benchmarks/instrument_frames.py [--robots 10] [--instrument tracker-2smr] [--plan paper48]

Analytic backend (the compliant equilibrium; the same model class as pymunk's), the paper preset,
robots 0..N-1, setup i drawn by ``draw_setup(instrument, [i, 7])`` unless ``--placement`` is given.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from fourrrr.calibration.registration import register
from fourrrr.compensation.calibrate import calibrate
from fourrrr.compensation.framed import FramedCompensator
from fourrrr.evaluation.baseline import evaluate
from fourrrr.measure import LaserTracker, plan, run_campaign, test_points
from fourrrr.measure.instrument import load_instrument
from fourrrr.measure.readings import run_instrument_campaign
from fourrrr.measure.setup import InstrumentSetup, SimulatedInstrument, draw_setup, parse_placement
from fourrrr.model.geometry import Geometry
from fourrrr.robots.presets import make_robot

METHODS = ("paper", "geometric", "geometric+idw")


def tool_rms_um(robot, comp, targets, setup: InstrumentSetup | None) -> float:
    """RMS true tool-point error [µm] of ``comp`` at ``targets`` (instrument frame when ``setup``)."""
    ev = evaluate(robot, comp, targets, seed=0)
    attained = ev.true_errors + targets  # base-frame poses reached
    if setup is None:
        d = attained[:, :2] - targets[:, :2]
    else:
        d = setup.tool_points(attained)[:, :2] - targets[:, :2]
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1)))) * 1e3


def one_robot(rs: int, instrument, plan_name: str, placement: str | None) -> dict[str, tuple[float, float]]:
    drawn = draw_setup(instrument, [rs, 7])
    setup = drawn if placement is None else InstrumentSetup(instrument, parse_placement(placement), drawn.uv_mm)
    robot = make_robot("paper", backend="analytic", seed=0, robot_seed=rs)
    desc = robot.geometry.robot
    nominal = Geometry.nominal(desc)
    targets = plan(plan_name, robot=desc)
    base = run_campaign(robot, LaserTracker(seed=[0, 1]), targets, progress=False)
    readings = run_instrument_campaign(robot, SimulatedInstrument(setup, seed=[0, 1]), targets, progress=False)
    reg = register(readings, nominal)
    m = reg.measurements(readings, nominal)
    p = test_points(desc)
    out = {}
    for method in METHODS:
        c_base = calibrate(base.targets, base.alpha_cmd, base.measured_poses, method, nominal)
        c_lab = FramedCompensator(
            calibrate(m.targets, m.alpha_cmd, m.measured_poses, method, nominal, sigma=m.sigma), instrument, reg
        )
        out[method] = (tool_rms_um(robot, c_base, p, None), tool_rms_um(robot, c_lab, setup.tool_points(p), setup))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", type=int, default=10)
    ap.add_argument("--instrument", default="tracker-2smr")
    ap.add_argument("--plan", default="paper48")
    ap.add_argument("--placement", default=None, help="THETA_DEG,TX_MM,TY_MM instead of the drawn setups")
    args = ap.parse_args()
    instrument = load_instrument(args.instrument)
    ratios: dict[str, list[float]] = {k: [] for k in METHODS}
    sums: dict[str, list[tuple[float, float]]] = {k: [] for k in METHODS}
    for rs in range(args.robots):
        res = one_robot(rs, instrument, args.plan, args.placement)
        for k, (b, i) in res.items():
            ratios[k].append(i / b)
            sums[k].append((b, i))
    print(
        f"instrument {instrument.name!r}, plan {args.plan}, robots 0..{args.robots - 1}"
        + ("" if args.placement is None else f", placement {args.placement}")
    )
    print("| method | base frame, exact mounts [µm] | instrument frame [µm] | ratio mean | ratio max |")
    print("|---|---|---|---|---|")
    for k in METHODS:
        b = math.sqrt(np.mean([x[0] ** 2 for x in sums[k]]))
        i = math.sqrt(np.mean([x[1] ** 2 for x in sums[k]]))
        print(f"| {k} | {b:.2f} | {i:.2f} | {np.mean(ratios[k]):.3f} | {max(ratios[k]):.3f} |")


if __name__ == "__main__":
    main()
