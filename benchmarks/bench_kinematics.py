#!/usr/bin/env python
"""Throughput of the batched kinematics: forward (servo and link models), inverse and
transfer_matrix, in poses per second (best of N repeats).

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

from fourrrr.model import forward, inverse
from fourrrr.model.error_model import transfer_matrix
from fourrrr.model.geometry import Geometry, random_errors

FORWARD_TARGET = 100_000  # poses/s


def _best(fn, repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def run(n: int, repeat: int, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    g_true = Geometry.from_errors(random_errors(rng, np.radians(0.05), 0.05))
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
    for name, fn in cases:
        fn()  # warm-up
        t = _best(fn, repeat)
        rows.append({"name": name, "n": n, "best_s": t, "poses_per_s": n / t})
    # sanity: the settled poses are within a millimetre of the targets
    err = np.abs(forward(g_true, cmds)[:, :2] - poses[:, :2]).max()
    return {
        "n": n,
        "repeat": repeat,
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "max_forward_offset_mm": float(err),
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
    print(f"{'operation':<22} {'best [s]':>10} {'poses/s':>12}")
    for r in res["results"]:
        print(f"{r['name']:<22} {r['best_s']:10.4f} {r['poses_per_s']:12,.0f}")
    fwd = min(r["poses_per_s"] for r in res["results"] if r["name"].startswith("forward"))
    ok = fwd >= FORWARD_TARGET
    print(f"forward target >= {FORWARD_TARGET:,} poses/s: {'met' if ok else 'MISSED'} (slowest model {fwd:,.0f})")
    if args.json:
        from fourrrr.io.files import atomic_write_text

        atomic_write_text(args.json, json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
