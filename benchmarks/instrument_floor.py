"""The learned model against its floor in a lab's instrument frame (issue 25, docs/instrument.md): the
structured model and the fit floor (the true model class fitted to the same noisy data) on robots
0..N-1 of the paper-no-backlash preset (the robot of the committed figures), measured (a) by the paper's tracker in the base frame and (b) by an
instrument in a drawn setup, the true tool-point error at P1..P8 and on a 13 x 13 grid [µm].

    python benchmarks/instrument_floor.py [INSTRUMENT] [N_ROBOTS]     # default tracker-2smr 5
"""

from __future__ import annotations

import sys

import numpy as np

from fourrrr.compensation import FitContext, fit_methods
from fourrrr.compensation.calibrate import framed, registered_measurements
from fourrrr.compensation.residual_mlp import MLPTrainConfig
from fourrrr.evaluation.baseline import evaluate
from fourrrr.evaluation.floor import fit_floor
from fourrrr.evaluation.instrument_study import evaluate_in_frame
from fourrrr.measure import LaserTracker, dense_grid, plan, run_campaign, test_points
from fourrrr.measure.instrument import shipped_instrument
from fourrrr.measure.readings import run_instrument_campaign
from fourrrr.measure.setup import SimulatedInstrument, draw_setup
from fourrrr.model.geometry import Geometry
from fourrrr.robots.presets import NO_BACKLASH_PRESET, make_robot


def rms(e):
    return float(np.sqrt(np.mean(e[:, 0] ** 2 + e[:, 1] ** 2))) * 1e3


def main() -> None:
    inst = shipped_instrument(sys.argv[1] if len(sys.argv) > 1 else "tracker-2smr")
    n = int(sys.argv[2]) if len(sys.argv) > 2 else 5
    for rs in range(n):
        robot = make_robot(NO_BACKLASH_PRESET, backend="analytic", seed=0, robot_seed=rs)
        desc = robot.geometry.robot
        nom = Geometry.nominal(desc)
        T = plan("paper48")
        setup = draw_setup(inst, [rs, 7])
        base = run_campaign(robot, LaserTracker(seed=[0, 1]), T, progress=False)
        r = run_instrument_campaign(robot, SimulatedInstrument(setup, seed=[0, 1]), T, progress=False)
        m, reg = registered_measurements(r, nom)
        cfg = {"structured": MLPTrainConfig(variant="structured", progress=False)}
        out = []
        for meas, frame in ((base, None), (m, reg)):
            ctx = FitContext(meas, training=cfg, robot=desc)
            comps = fit_methods(ctx)
            learned = comps["mlp-structured"]
            floor = fit_floor(
                ctx.calibrate("geometric").geometry,
                meas.alpha_cmd,
                meas.measured_poses,
                robot.nongeometric,
                noise=None if meas.sigma is None else meas.sigma,
            )
            for c in (learned, floor):
                if frame is None:
                    out.append(
                        (
                            rms(evaluate(robot, c, test_points(), seed=0).true_errors),
                            rms(evaluate(robot, c, dense_grid(13, 60.0), seed=0).true_errors),
                        )
                    )
                else:
                    f = framed(c, inst, frame)
                    out.append(
                        (
                            rms(evaluate_in_frame(robot, f, setup, test_points()).true_errors),
                            rms(evaluate_in_frame(robot, f, setup, dense_grid(13, 60.0)).true_errors),
                        )
                    )
        (lb, fb, li, fi) = out
        print(
            f"robot {rs}: base learned {lb[0]:.2f}/{lb[1]:.2f} floor {fb[0]:.2f}/{fb[1]:.2f} (x{lb[0] / fb[0]:.2f}/{lb[1] / fb[1]:.2f})  | instrument learned {li[0]:.2f}/{li[1]:.2f} floor {fi[0]:.2f}/{fi[1]:.2f} (x{li[0] / fi[0]:.2f}/{li[1] / fi[1]:.2f})",
            flush=True,
        )


if __name__ == "__main__":
    main()
