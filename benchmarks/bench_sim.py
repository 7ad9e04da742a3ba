"""Benchmark of fourrrr.robots.pymunk_robot.PymunkRobot: move time, settle steps, loop-closure gap and pose error.

    python benchmarks/bench_sim.py [--moves 200] [--robots paper-4rrr 3rrr-120 4rrr-asym] [--json PATH]

For each robot (SPEC §11; default the three shipped ones: n = 4, 3 and the asymmetric n = 4):
nominal-ish geometry (a random 7n-vector, 0.05° / 0.05 mm sigma), non-geometric errors off,
commands from the nominal model's inverse kinematics (so a redundant robot's servos preload each
other). Each move starts from the previous settled state; the move sizes are 1 mm and 20 mm,
random directions, kept inside the robot's study square (the paper's: 160 mm). The pose error is
against the analytic settled pose (for a 3RRR the exact forward kinematics from the previous pose).
The issue's bound: a move <= 2 ms.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from fourrrr.model import forward, inverse
from fourrrr.model.description import load_robot
from fourrrr.model.geometry import Geometry, random_errors
from fourrrr.robots import pymunk_robot as sim

ROBOTS = ("paper-4rrr", "3rrr-120", "4rrr-asym")  # the shipped robots: n = 4, 3, asymmetric 4
MOVE_BOUND_MS = 2.0  # issue 14: a pymunk move in at most this [ms]


def run(step_mm: float, moves: int, seed: int, robot_name: str = "paper-4rrr") -> dict:
    rng = np.random.default_rng(seed)
    desc = load_robot(robot_name)
    g = Geometry.from_errors(random_errors(rng, np.radians(0.05), 0.05, desc.n_chains), desc)
    nominal = g.nominal_of()
    half = desc.workspace.half_width_mm
    robot = sim.PymunkRobot(g)
    target = np.zeros(3)
    ref = robot.move(inverse(nominal, target))
    ms, steps, gaps, err_xy, err_phi = [], [], [], [], []
    for _ in range(moves):
        while True:
            ang = rng.uniform(0, 2 * np.pi)
            nxt = target + np.array([step_mm * np.cos(ang), step_mm * np.sin(ang), 0.0])
            if np.all(np.abs(nxt[:2]) <= half):
                break
        target = nxt
        a = inverse(nominal, target)
        t0 = time.perf_counter()
        pose = robot.move(a)
        ms.append((time.perf_counter() - t0) * 1e3)
        ref = forward(g, a, initial=ref) if desc.n_chains == 3 else forward(g, a)
        settle = robot.last_settle
        assert settle is not None  # set by every move
        steps.append(settle.steps)
        gaps.append(settle.gap_mm)
        err_xy.append(float(np.hypot(*(pose[:2] - ref[:2]))))
        err_phi.append(abs(float(pose[2] - ref[2])))
    return {
        "robot": robot_name,
        "n_chains": desc.n_chains,
        "step_mm": step_mm,
        "moves": moves,
        "median_ms": float(np.median(ms)),
        "p90_ms": float(np.percentile(ms, 90)),
        "max_ms": float(np.max(ms)),
        "median_steps": float(np.median(steps)),
        "max_steps": int(np.max(steps)),
        "max_gap_mm": float(np.max(gaps)),
        "max_err_xy_mm": float(np.max(err_xy)),
        "max_err_phi_rad": float(np.max(err_phi)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--moves", type=int, default=200, help="moves per size (default 200)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--robots", nargs="+", default=list(ROBOTS), help=f"robot names or files (default {ROBOTS})")
    ap.add_argument("--json", metavar="PATH", help="also write the numbers as JSON here")
    args = ap.parse_args()
    rows = [run(s, args.moves, args.seed, r) for r in args.robots for s in (1.0, 20.0)]
    print(
        f"PymunkRobot: dt {sim.DT_S:g} s, {sim.SOLVER_ITERATIONS} iterations, check every {sim.CHECK_EVERY_STEPS} steps"
    )
    print(
        f"{'robot':>10} {'n':>2} {'move':>7} {'median ms':>10} {'p90 ms':>8} {'steps med/max':>14} {'max gap mm':>11} "
        f"{'max |dxy| mm':>13} {'max |dphi| rad':>15}"
    )
    for r in rows:
        print(
            f"{r['robot']:>10} {r['n_chains']:2d} {r['step_mm']:5.0f}mm {r['median_ms']:10.3f} {r['p90_ms']:8.3f} "
            f"{r['median_steps']:7.0f}/{r['max_steps']:<6d} {r['max_gap_mm']:11.2e} {r['max_err_xy_mm']:13.2e} "
            f"{r['max_err_phi_rad']:15.2e}"
        )
    worst = max(r["p90_ms"] for r in rows)
    print(
        f"p90 move time at most {worst:.3f} ms: {'within' if worst <= MOVE_BOUND_MS else 'OVER'} the {MOVE_BOUND_MS:g} ms bound"
    )
    if args.json:
        meta = {
            "dt_s": sim.DT_S,
            "iterations": sim.SOLVER_ITERATIONS,
            "check_every_steps": sim.CHECK_EVERY_STEPS,
            "move_bound_ms": MOVE_BOUND_MS,
        }
        from fourrrr.io.files import atomic_write_text

        atomic_write_text(args.json, json.dumps({"config": meta, "results": rows}, indent=2))


if __name__ == "__main__":
    main()
