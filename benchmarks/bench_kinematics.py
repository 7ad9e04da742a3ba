#!/usr/bin/env python
"""Throughput of the batched kinematics: forward (servo and link models), inverse and
transfer_matrix, in poses per second (best of N repeats), on the paper's 4RRR; and batched
forward of the shipped n = 3 (3rrr-120) and asymmetric n = 4 (4rrr-asym) robots.

Usage: python benchmarks/bench_kinematics.py [--n 100000] [--repeat 3] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import numpy as np

from fourrrr.model import forward, inverse, shipped_robot
from fourrrr.model.error_model import transfer_matrix
from fourrrr.model.geometry import Geometry, random_errors

#: Robots whose batched forward is timed besides the paper's (SPEC §11; issue 14: >= 100,000 poses/s).
OTHER_ROBOTS = ("3rrr-120", "4rrr-asym")

FORWARD_TARGET = 100_000  # poses/s


def _best(fn, repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _study_poses(robot, rng: np.random.Generator, n: int) -> np.ndarray:
    """n random poses of the robot's study square and phi range, shape (n, 3) [mm, mm, rad]."""
    ws = robot.workspace
    return np.column_stack(
        [
            rng.uniform(-ws.half_width_mm, ws.half_width_mm, (n, 2)),
            rng.uniform(-1, 1, n) * np.radians(ws.phi_half_range_deg),
        ]
    )


def run(n: int, repeat: int, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    g_true = Geometry.from_errors(random_errors(rng, np.radians(0.05), 0.05, 4))
    nominal = Geometry.nominal()
    poses = np.column_stack([rng.uniform(-80, 80, (n, 2)), rng.uniform(-0.1, 0.1, n)])
    cmds = inverse(nominal, poses)  # nominal-model commands on a robot with errors
    rows = []
    cases = [
        ("forward servo", lambda: forward(g_true, cmds, model="servo")),
        ("forward link", lambda: forward(g_true, cmds, model="link")),
        ("inverse", lambda: inverse(g_true, poses)),
        ("transfer_matrix Je", lambda: transfer_matrix(nominal, poses)),
        ("transfer_matrix Je_W", lambda: transfer_matrix(nominal, poses, weighted=True)),
    ]
    # sanity: the settled poses are within a millimetre of the targets
    offsets = {"paper-4rrr": float(np.abs(forward(g_true, cmds)[:, :2] - poses[:, :2]).max())}
    for name in OTHER_ROBOTS:  # the same on another robot: its own errors, study square and commands
        robot = shipped_robot(name)
        r_true = Geometry.from_errors(random_errors(rng, np.radians(0.05), 0.05, robot.n_chains), robot=robot)
        r_poses = _study_poses(robot, rng, n)
        r_cmds = inverse(Geometry.nominal(robot), r_poses)
        offsets[name] = float(np.abs(forward(r_true, r_cmds)[:, :2] - r_poses[:, :2]).max())
        for model in ("servo", "link"):
            cases.append((f"forward {model} {name}", lambda g=r_true, a=r_cmds, m=model: forward(g, a, model=m)))
    for name, fn in cases:
        fn()  # warm-up
        t = _best(fn, repeat)
        rows.append({"name": name, "n": n, "best_s": t, "poses_per_s": n / t})
    return {
        "n": n,
        "repeat": repeat,
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "max_forward_offset_mm": offsets["paper-4rrr"],
        "max_forward_offset_mm_by_robot": offsets,
        "forward_target_poses_per_s": FORWARD_TARGET,
        "results": rows,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100_000, help="poses per batch (default 100000)")
    ap.add_argument("--repeat", type=int, default=3, help="repeats, best taken (default 3)")
    ap.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    args = ap.parse_args(argv)
    res = run(args.n, args.repeat)
    print(
        f"fourrrr kinematics benchmark: {res['n']} poses, best of {res['repeat']}, "
        f"python {res['python']}, numpy {res['numpy']}, {res['cpus']} CPUs"
    )
    print(f"{'operation':<32} {'best [s]':>10} {'poses/s':>12}")
    for r in res["results"]:
        print(f"{r['name']:<32} {r['best_s']:10.4f} {r['poses_per_s']:12,.0f}")
    forwards = [r for r in res["results"] if r["name"].startswith("forward")]
    slowest = min(forwards, key=lambda r: r["poses_per_s"])
    fwd = slowest["poses_per_s"]
    ok = fwd >= FORWARD_TARGET
    print(
        f"forward target >= {FORWARD_TARGET:,} poses/s (n = 3 and n = 4): {'met' if ok else 'MISSED'} "
        f"(slowest {slowest['name']}: {fwd:,.0f})"
    )
    if args.json:
        from fourrrr.io.files import atomic_write_text

        atomic_write_text(args.json, json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
