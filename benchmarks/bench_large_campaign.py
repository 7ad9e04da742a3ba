"""Large-campaign benchmark: a lab CSV of 10^5 rows through `python training/train_residual.py
--measurements` (target ≤ 5 minutes on 2 cores: every stage linear or n log n in the rows) and
through `fourrrr calibrate` and `fourrrr compensate` (10^5 targets on the 10^5-point IDW model).

Run: python benchmarks/bench_large_campaign.py [--rows 100000] [--json PATH]

The CSV is a simulated campaign (the analytic backend, the paper-no-backlash preset's embedded robot, random
targets over the 120 mm square at φ = 0, straight from pose to pose); each command runs as a child
pinned to two cores, and its peak resident memory is the child's own (``ru_maxrss``).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from common import pinned_cpus, write_json

ROOT = Path(__file__).resolve().parents[1]
LIMIT_S = 300  # the bound on train_residual.py for 10^5 rows on 2 cores [s]
CORES = 2  # CI's and the machine [-]


def campaign_csv(path: Path, rows: int, seed: int = 0) -> None:
    """Write a simulated ``rows``-row measurement CSV (SPEC §10) to ``path``."""
    from fourrrr.measure import LaserTracker, run_campaign, write_csv
    from fourrrr.robots.presets import NO_BACKLASH_PRESET, make_robot

    rng = np.random.default_rng(seed)
    targets = np.column_stack([np.round(rng.uniform(-60.0, 60.0, (rows, 2)), 3), np.zeros(rows)])
    robot = make_robot(NO_BACKLASH_PRESET, backend="analytic", seed=seed)  # the committed figures' robot
    write_csv(path, run_campaign(robot, LaserTracker(), targets, return_home=False, progress=False))


def timed(args: list[str], cwd: Path) -> tuple[float, float]:
    """Wall time [s] and peak RSS [MB] of one child run of ``args`` pinned to :data:`CORES` cores
    (``os.wait4``: that child's own rusage, not the largest of every child so far)."""
    _, pin = pinned_cpus(CORES)
    with open(cwd / "stderr.txt", "w+") as err:
        t = time.perf_counter()
        proc = subprocess.Popen(args, cwd=cwd, stdout=subprocess.DEVNULL, stderr=err, preexec_fn=pin)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t
        proc.returncode = os.waitstatus_to_exitcode(status)
        if proc.returncode:
            err.seek(0)
            raise SystemExit(f"{' '.join(args)} failed ({proc.returncode}):\n{err.read()[-2000:]}")
    return wall, usage.ru_maxrss / 1024.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=100_000, help="rows of the simulated campaign (default 100000)")
    ap.add_argument("--json", metavar="PATH", help="also write the figures as JSON here")
    args = ap.parse_args()
    result: dict = {"benchmark": "large_campaign", "rows": args.rows, "limit_s": LIMIT_S, "cores": CORES}
    cli = [sys.executable, "-m", "fourrrr.cli"]
    with tempfile.TemporaryDirectory() as tmp:
        w = Path(tmp)
        t = time.perf_counter()
        campaign_csv(w / "big.csv", args.rows)
        result["simulate_s"] = time.perf_counter() - t
        result["csv_mb"] = (w / "big.csv").stat().st_size / 1e6
        train = [sys.executable, str(ROOT / "training" / "train_residual.py"), "--measurements", "big.csv"]
        result["train_residual_s"], result["train_residual_peak_mb"] = timed(
            [*train, "--out", "m.json", "--no-progress"], w
        )
        print(
            f"train_residual.py --measurements ({args.rows} rows): {result['train_residual_s']:.1f} s, "
            f"peak {result['train_residual_peak_mb']:.0f} MB (limit {LIMIT_S} s)"
        )
        result["calibrate_s"], result["calibrate_peak_mb"] = timed([*cli, "calibrate", "big.csv", "-o", "idw.json"], w)
        print(f"fourrrr calibrate: {result['calibrate_s']:.1f} s, peak {result['calibrate_peak_mb']:.0f} MB")
        rng = np.random.default_rng(1)
        targets = np.column_stack([rng.uniform(-55.0, 55.0, (args.rows, 2)), np.zeros(args.rows)])
        from fourrrr.measure import write_targets_csv

        write_targets_csv(w / "targets.csv", targets)
        comp = [*cli, "compensate", "--model", "idw.json", "--targets", "targets.csv", "-o", "c.csv"]
        result["compensate_s"], result["compensate_peak_mb"] = timed(comp, w)
        print(f"fourrrr compensate ({args.rows} targets, {args.rows}-point IDW): {result['compensate_s']:.1f} s")
    write_json(args.json, result)
    return 0 if result["train_residual_s"] <= LIMIT_S else 1


if __name__ == "__main__":
    sys.exit(main())
