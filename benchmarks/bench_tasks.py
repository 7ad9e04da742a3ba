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
- **oracle-tracking floor** (a task whose robot drifts, ``FourRRR-Drift-v0``): over the drifting
  sequence, the target-only floor of the errors less what the drift did to each move: what a
  compensator that knows the temperature can at best reach. Its target-only floor is that of a static
  compensator on the drifting robot, and its same-path floor the robot's without drift (the servos'
  scatter does not drift).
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
from fourrrr.rl.evaluation import evaluate_approaches, oracle_floor, repeatability_floor, rms_stats, target_only_floor
from fourrrr.robots import NO_BACKLASH_PRESET
from fourrrr_env import ENV_ID, TASKS


def floors(preset: str, robot: str | None, backend: str, seed: int, drift: bool = False) -> dict:
    desc = load_robot(robot)
    same = repeatability_floor(None, preset=preset, backend=backend, robot=desc, seed=seed)["true_pos_rms_um"]
    ev = evaluate_approaches({"base": None}, preset=preset, backend=backend, robot=desc, seed=seed, drift=drift)
    b = ev["base"]
    row = {"seed": seed, "same_path_um": same, "target_only_um": target_only_floor(b["true"], b["point"])["pos_rms_um"]}
    if drift:
        row["oracle_um"] = oracle_floor(b["true"], b["shift"], b["point"])["pos_rms_um"]
        row["drift_rms_um"] = rms_stats(b["shift"])["pos_rms_um"]  # what the expansion does at P1..P8
    return row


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
        preset, robot, drift = kw.get("preset", NO_BACKLASH_PRESET), kw.get("robot"), kw.get("drift", "none") != "none"
        per_seed = [floors(preset, robot, args.backend, s, drift) for s in args.seeds]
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
        if drift:
            rows[-1]["oracle_um"], rows[-1]["oracle_se_um"] = _mean_se([r["oracle_um"] for r in per_seed])
            rows[-1]["drift_rms_um"], rows[-1]["drift_rms_se_um"] = _mean_se([r["drift_rms_um"] for r in per_seed])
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
