#!/usr/bin/env python
"""Benchmark: ``fourrrr report --preset paper --robots 10`` from an empty cache (issue: <= 10 min
on 2 CPU cores), then the same command again (everything from the cache); and the overhead of the
Dask engine against the local pool: a quick study (``--quick --robots 2``) from an empty cache on
``--engine local`` and on ``--engine dask`` (a LocalCluster of as many workers), one after the other
in the same run, their wall times, the ratio and the extra seconds per job.

    python benchmarks/bench_report.py [--cores 2] [--robots 10] [--json PATH] [--engines-only]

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
    ap.add_argument("--engines-only", action="store_true", help="only the local-vs-Dask comparison")
    args = ap.parse_args()

    cpus, pre = pinned_cpus(args.cores)
    workers = len(cpus) if cpus else args.cores
    engines = engine_overhead(workers, pre)
    if engines is None:
        return 1
    result: dict = {"benchmark": "report", "engines": engines}
    if not args.engines_only and full_report(args, cpus, pre, workers, result):
        return 1
    write_json(args.json, result)
    return 0


def _quick_study(out: Path, workers: int, pre, engine: str) -> tuple[float, dict] | None:
    """(wall time of the command, study.json's timing) of a quick 2-robot study from an empty cache."""
    cmd = [sys.executable, "-m", "fourrrr.studies.report", "--quick", "--robots", "2", "--out", str(out)]
    cmd += ["--models-dir", str(out / "no-models"), "--workers", str(workers), "--no-progress", "--engine", engine]
    t = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, preexec_fn=pre)
    wall = time.perf_counter() - t
    if r.returncode:
        print(r.stdout[-3000:], r.stderr[-3000:], sep="\n")
        return None
    return wall, json.loads((out / "study.json").read_text())["timing"]


def engine_overhead(workers: int, pre) -> dict | None:
    """The quick study on the local pool and on a Dask LocalCluster of ``workers`` workers."""
    runs = {}
    with tempfile.TemporaryDirectory() as tmp:
        for engine in ("local", "dask"):
            got = _quick_study(Path(tmp) / engine, workers, pre, engine)
            if got is None:
                return None
            runs[engine] = {"command_wall_s": got[0], "study_wall_s": got[1]["wall_s"], "jobs": got[1]["jobs_run"]}
    local, dask = runs["local"], runs["dask"]
    out = {
        "command": "fourrrr report --quick --robots 2 --engine local|dask",
        "workers": workers,
        **runs,
        "ratio": dask["study_wall_s"] / local["study_wall_s"],
        "overhead_per_job_s": (dask["study_wall_s"] - local["study_wall_s"]) / local["jobs"],
    }
    print(
        f"quick study ({local['jobs']} jobs) on {workers} worker(s): local pool {local['study_wall_s']:.1f} s, "
        f"dask LocalCluster {dask['study_wall_s']:.1f} s (x{out['ratio']:.2f}, "
        f"{out['overhead_per_job_s']:+.2f} s per job)"
    )
    return out


def full_report(args, cpus, pre, workers: int, result: dict) -> int:
    """The 10-robot report, cold then resumed; adds its figures to ``result``; 1 on a failure."""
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
            str(workers),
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
    result |= {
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
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
