#!/usr/bin/env python
"""Benchmark: `python training/train_rl.py` end to end (issue: a full training run <= 15 min on 2
CPU cores), with its figures (policy vs base on P1..P8, budget, repeatability floor).

    python benchmarks/bench_train_rl.py [--cores 2] [--json PATH] [--keep PATH] [-- extra train_rl.py args]

Runs the training script in a subprocess pinned to ``--cores`` CPUs (``os.sched_setaffinity``,
where the OS has it), the policy written to a temp folder (or ``--keep PATH``), and times it. The study's numbers are
read back from the saved policy's metadata.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import pinned_cpus, write_json

ROOT = Path(__file__).resolve().parents[1]
LIMIT_S = 15 * 60  # the limit for a full training run on 2 cores [s]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cores", type=int, default=2, help="CPUs to pin the run to (default 2)")
    ap.add_argument("--json", metavar="PATH", help="also write the figures as JSON here")
    ap.add_argument(
        "--keep",
        metavar="PATH",
        help="save the trained policy here (e.g. models/rl_policy.json) instead of a temp folder",
    )
    ap.add_argument("extra", nargs="*", help="further train_rl.py arguments (after --)")
    args = ap.parse_args()

    cpus, pre = pinned_cpus(args.cores)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.keep).resolve() if args.keep else Path(tmp) / "policy.json"
        cmd = [sys.executable, str(ROOT / "training" / "train_rl.py"), "--out", str(out), "--no-progress", *args.extra]
        t = time.perf_counter()
        r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, preexec_fn=pre)
        wall = time.perf_counter() - t
        ru = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = ru.ru_utime + ru.ru_stime
        if r.returncode:
            print(r.stdout[-3000:], r.stderr[-3000:], sep="\n")
            return 1
        payload = json.loads(out.read_text())["payload"]
    print(r.stdout)
    ev = payload.get("evaluation", {})
    result = {
        "benchmark": "train_rl",
        "command": " ".join(["python training/train_rl.py", *args.extra]),
        "cpus": cpus if cpus is not None else os.cpu_count(),
        "wall_s": wall,
        "cpu_s": cpu,
        "load_average_1min_at_end": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
        "limit_s": LIMIT_S,
        "within_limit": wall <= LIMIT_S,
        "training": payload.get("training"),
        "budget_per_seed": payload.get("budget"),
        "per_seed": ev.get("per_seed"),
        "summary": ev.get("summary"),
        "floor": ev.get("floor"),
        "platform": {
            "python": platform.python_version(),
            "machine": platform.machine(),
            "processor": platform.processor(),
            **payload.get("versions", {}),
        },
    }
    print(
        f"train_rl.py end to end on {len(cpus) if cpus else os.cpu_count()} CPU(s): {wall:.0f} s "
        f"(limit {LIMIT_S} s: {'ok' if wall <= LIMIT_S else 'OVER'}); CPU time {cpu:.0f} s "
        f"(the wall time of an unshared core; load average now {result['load_average_1min_at_end']})"
    )
    write_json(args.json, result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
