#!/usr/bin/env python
"""Benchmark: ``fourrrr report --preset paper --robots 10`` from an empty cache (issue: <= 10 min
on 2 CPU cores), then the same command again (everything from the cache).

    python benchmarks/bench_report.py [--cores 2] [--robots 10] [--json PATH]

The report is written to a temp folder; the run is pinned to ``--cores`` CPUs
(``os.sched_setaffinity``, where the OS has it) and its study runs that many worker processes.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import pinned_cpus, write_json

ROOT = Path(__file__).resolve().parents[1]
LIMIT_S = 10 * 60  # the limit for --robots 10 on 2 cores [s]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cores", type=int, default=2, help="CPUs to pin the run to (default 2)")
    ap.add_argument("--robots", type=int, default=10, help="drawn robots (default 10)")
    ap.add_argument("--json", metavar="PATH", help="also write the figures as JSON here")
    args = ap.parse_args()

    cpus, pre = pinned_cpus(args.cores)
    walls = []
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [
            sys.executable,
            "-m",
            "fourrrr.studies.report",
            "--preset",
            "paper",
            "--robots",
            str(args.robots),
            "--out",
            str(Path(tmp) / "paper"),
            "--workers",
            str(len(cpus) if cpus else args.cores),
            "--no-progress",
        ]
        for _ in range(2):  # cold, then resumed from the cache
            t = time.perf_counter()
            r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, preexec_fn=pre)
            walls.append(time.perf_counter() - t)
            if r.returncode:
                print(r.stdout[-3000:], r.stderr[-3000:], sep="\n")
                return 1
        study = json.loads((Path(tmp) / "paper" / "study.json").read_text())
    result = {
        "benchmark": "report",
        "command": f"fourrrr report --preset paper --robots {args.robots}",
        "cpus": cpus if cpus is not None else os.cpu_count(),
        "wall_s": walls[0],
        "resumed_wall_s": walls[1],
        "limit_s": LIMIT_S,
        "within_limit": walls[0] <= LIMIT_S,
        "job_wall_s": study["timing"]["job_wall_s"] if "timing" in study else None,
        "platform": {"python": platform.python_version(), "machine": platform.machine()},
    }
    print(
        f"fourrrr report --robots {args.robots} on {len(cpus) if cpus else os.cpu_count()} CPU(s): "
        f"{walls[0]:.0f} s cold (limit {LIMIT_S} s: {'ok' if walls[0] <= LIMIT_S else 'OVER'}), "
        f"{walls[1]:.1f} s from the cache"
    )
    write_json(args.json, result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
