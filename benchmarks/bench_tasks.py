#!/usr/bin/env python
"""The floors of the registered tasks (issue 26): how much of the error a compensator can remove
when it knows the target only, and when it also knows the path the robot came by.

    python benchmarks/bench_tasks.py [--seeds 0 1 2] [--backend pymunk] [--json PATH]

For each task (``FourRRR-v0`` and the variants of ``fourrrr_env.TASKS``), on its robot and preset,
the base "none" (nominal inverse kinematics), the evaluation protocol of ``fourrrr.rl.evaluation``:
- **target-only floor**: each of P1..P8 approached 20 times from random previous targets; the RMS
  scatter of the true |δxy| about each point's mean. A static compensator (a function of the target)
  can at best remove that mean, so it cannot go below this.
- **same-path floor**: each point approached 20 times along the same path (the same previous target,
  the same commands); the scatter about the mean is servo noise and slips, what any deterministic
  compensator that also knows the approach can at best reach.
A task where history matters has a target-only floor well above its same-path floor.
Mean and standard error over the seeds.
"""

from __future__ import annotations

import argparse
import math

import numpy as np
from common import machine, write_json

import fourrrr  # noqa: F401  (registers the envs)
from fourrrr.model.description import load_robot
from fourrrr.rl.evaluation import evaluate_approaches, repeatability_floor, target_only_floor
from fourrrr_env import ENV_ID, TASKS


def floors(preset: str, robot: str | None, backend: str, seed: int) -> dict:
    desc = load_robot(robot)
    same = repeatability_floor(None, preset=preset, backend=backend, robot=desc, seed=seed)["true_pos_rms_um"]
    ev = evaluate_approaches({"base": None}, preset=preset, backend=backend, robot=desc, seed=seed)
    target = target_only_floor(ev["base"]["true"], ev["base"]["point"])["pos_rms_um"]
    return {"seed": seed, "same_path_um": same, "target_only_um": target}


def _mean_se(xs: list[float]) -> tuple[float, float]:
    a = np.array(xs)
    return float(a.mean()), float(a.std(ddof=1) / math.sqrt(len(a))) if len(a) > 1 else math.nan


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--backend", choices=("pymunk", "analytic"), default="pymunk", help="the envs' default: pymunk")
    ap.add_argument("--json", metavar="PATH", help="also write the numbers as JSON here")
    args = ap.parse_args()
    tasks = {ENV_ID: {}} | {tid: dict(kw) for tid, (_, kw) in TASKS.items()}
    rows = []
    for tid, kw in tasks.items():
        preset, robot = kw.get("preset", "paper"), kw.get("robot")
        per_seed = [floors(preset, robot, args.backend, s) for s in args.seeds]
        same, same_se = _mean_se([r["same_path_um"] for r in per_seed])
        target, target_se = _mean_se([r["target_only_um"] for r in per_seed])
        rows.append(
            {
                "task": tid,
                "preset": preset,
                "robot": load_robot(robot).name,
                "same_path_um": same,
                "same_path_se_um": same_se,
                "target_only_um": target,
                "target_only_se_um": target_se,
                "per_seed": per_seed,
            }
        )
        print(
            f"{tid:>20} ({preset}, {load_robot(robot).name}): target-only floor {target:.2f} ± {target_se:.2f} µm, "
            f"same-path floor {same:.2f} ± {same_se:.2f} µm, ratio {target / same:.2f}"
        )
    if args.json:
        doc = {
            "config": machine(
                seeds=args.seeds,
                backend=args.backend,
            ),
            "tasks": rows,
        }
        write_json(args.json, doc)


if __name__ == "__main__":
    main()
