"""Calibration benchmark: `fourrrr calibrate` on the paper's 48 poses (target ≤ 1 s) and
batched compensation (target ≥ 100,000 target poses/s).

Run: python benchmarks/bench_calibration.py [--json PATH]
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from fourrrr.calibration import calibrate
from fourrrr.measurement import CALIBRATION_PLAN, LaserTracker, run_campaign, write_csv
from fourrrr.presets import make_robot


def best_of(fn, repeat: int = 3) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the figures to this file")
    ap.add_argument("--n-targets", type=int, default=100_000)
    args = ap.parse_args()
    m = run_campaign(make_robot("paper", seed=0), LaserTracker(seed=1), CALIBRATION_PLAN, progress=False)
    results: dict[str, float] = {}
    for method in ("paper", "geometric", "geometric+idw"):
        results[f"identify_{method}_s"] = best_of(lambda: calibrate(m.targets, m.alpha_cmd, m.measured_poses, method))
    with tempfile.TemporaryDirectory() as tmp:
        csv = Path(tmp) / "data.csv"
        write_csv(csv, m)
        cmd = [sys.executable, "-m", "fourrrr.cli", "calibrate", str(csv), "-o", str(Path(tmp) / "m.json")]
        results["cli_calibrate_wall_s"] = best_of(lambda: subprocess.run(cmd, check=True, capture_output=True))
    rng = np.random.default_rng(0)
    targets = np.column_stack([rng.uniform(-60, 60, args.n_targets), rng.uniform(-60, 60, args.n_targets),
                               np.zeros(args.n_targets)])
    for method in ("geometric", "geometric+idw"):
        comp, _ = calibrate(m.targets, m.alpha_cmd, m.measured_poses, method)
        results[f"compensate_{method}_poses_per_s"] = args.n_targets / best_of(lambda: comp.command(targets))
    print(f"{'figure':<40}{'value':>14}")
    for k, v in results.items():
        print(f"{k:<40}{v:>14.4g}")
    if args.json:
        from fourrrr.fileio import atomic_write_text

        atomic_write_text(args.json, json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
