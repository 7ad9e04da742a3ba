"""What an instrument's own frame costs (issue 25, docs/instrument.md): every model-based method on the
same robot, measured (a) by the paper's tracker in the base frame with exact mounts and (b) by a lab's
instrument metres away at any angle, its points mm off their nominal mounts; the true tool-point error
in the frame the targets were given in, at P1..P8 and on a 13 x 13 grid of the calibration square.

    python benchmarks/instrument_frames.py [--robots 10] [--instrument tracker-2smr] [--plan paper48]
                                           [--placement THETA_DEG,TX_MM,TY_MM]

Analytic backend (the compliant equilibrium; the same model class as pymunk's), the paper-no-backlash preset (the robot of the committed figures),
robots 0..N-1, setup i drawn by ``draw_setup(instrument, [i, 7])`` unless ``--placement`` is given.
The library does the work (``fourrrr.evaluation.baseline_study`` and ``instrument_study``).
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from fourrrr.evaluation.baseline import baseline_study
from fourrrr.evaluation.instrument_study import instrument_study
from fourrrr.measure import LaserTracker, plan, plan_approaches
from fourrrr.measure.instrument import load_instrument
from fourrrr.measure.setup import InstrumentSetup, draw_setup, parse_placement
from fourrrr.robots.presets import NO_BACKLASH_PRESET, make_robot

METHODS = ("paper", "geometric", "geometric+idw")
DENSE_SIDE = 13


def rms_um(evaluation) -> float:
    e = evaluation.true_errors
    return float(np.sqrt(np.mean(e[:, 0] ** 2 + e[:, 1] ** 2))) * 1e3


def one_robot(rs: int, instrument, plan_name: str, placement: str | None) -> dict[str, tuple[float, ...]]:
    """Per method: (base P1..P8, instrument P1..P8, base grid, instrument grid) RMS |δxy| [µm]."""
    drawn = draw_setup(instrument, [rs, 7])
    setup = drawn if placement is None else InstrumentSetup(instrument, parse_placement(placement), drawn.uv_mm)
    robot = make_robot(NO_BACKLASH_PRESET, backend="analytic", seed=0, robot_seed=rs)
    targets = plan(plan_name, robot=robot.geometry.robot)
    approach = plan_approaches(plan_name, robot=robot.geometry.robot)  # a plan's own starts (direction-varied)
    base = baseline_study(robot, LaserTracker(seed=[0, 1]), targets, DENSE_SIDE, approach_from=approach)
    lab = instrument_study(robot, setup, targets, DENSE_SIDE, approach_from=approach)
    return {
        k: (rms_um(base["held_out"][k]), rms_um(lab["held_out"][k]), rms_um(base["dense"][k]), rms_um(lab["dense"][k]))
        for k in METHODS
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", type=int, default=10)
    ap.add_argument("--instrument", default="tracker-2smr")
    ap.add_argument("--plan", default="paper48")
    ap.add_argument("--placement", default=None, help="THETA_DEG,TX_MM,TY_MM instead of the drawn setups")
    args = ap.parse_args()
    instrument = load_instrument(args.instrument)
    rows = [one_robot(rs, instrument, args.plan, args.placement) for rs in range(args.robots)]
    print(
        f"instrument {instrument.name!r}, plan {args.plan}, robots 0..{args.robots - 1}"
        + ("" if args.placement is None else f", placement {args.placement}")
    )
    print(
        "| method | P1..P8 base [µm] | P1..P8 instrument [µm] | ratio mean / max | grid base [µm] | grid instrument [µm] | ratio mean / max |"
    )
    print("|---|---|---|---|---|---|---|")
    for k in METHODS:
        v = np.array([r[k] for r in rows])
        agg = [math.sqrt(float(np.mean(v[:, j] ** 2))) for j in range(4)]
        held, grid = v[:, 1] / v[:, 0], v[:, 3] / v[:, 2]
        print(
            f"| {k} | {agg[0]:.2f} | {agg[1]:.2f} | {held.mean():.3f} / {held.max():.3f} | {agg[2]:.2f} | {agg[3]:.2f} | "
            f"{grid.mean():.3f} / {grid.max():.3f} |"
        )


if __name__ == "__main__":
    main()
