"""Benchmark: `python training/train_residual.py` end to end (issue: <= 60 s on 2 cores), and the
structured vs pose-space variants over robots 0..N-1 on P1..P8.

    taskset -c 0,1 python benchmarks/bench_train_residual.py [--seeds 5] [--robot 3rrr-120] [--json PATH]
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

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=5, help="robots 0..N-1 for the variant comparison (0: skip)")
    ap.add_argument("--json", metavar="PATH", help="also write the figures as JSON here")
    ap.add_argument("--robot", help="robot description: a shipped name or a .toml file (default the paper's 4RRR)")
    args = ap.parse_args()
    result: dict = {"benchmark": "train_residual", "limit_s": 60, "robot": args.robot or "paper-4rrr"}
    robot_args = [] if args.robot is None else ["--robot", args.robot]
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        r = subprocess.run(
            [
                sys.executable,
                str(ROOT / "training" / "train_residual.py"),
                "--out",
                str(Path(tmp) / "m.json"),
                "--no-progress",
                *robot_args,
            ],
            capture_output=True,
            text=True,
        )
        wall = time.perf_counter() - t
    if r.returncode:
        print(r.stderr)
        return 1
    print(f"train_residual.py end to end: {wall:.1f} s (limit 60 s)")
    result["wall_s"] = wall
    if args.seeds:
        from fourrrr.compensation.registry import BEFORE, METHODS
        from fourrrr.evaluation.metrics import reduction_pct
        from fourrrr.model.description import load_robot
        from fourrrr.robots import NO_BACKLASH_PRESET
        from fourrrr.studies import story as pipeline

        L = {k: m.table_label for k, m in METHODS.items()}
        rms = {k: [] for k in ("paper", "geometric+idw", "mlp-structured", "mlp-pose")}
        for s in range(args.seeds):
            res = pipeline.run_story(
                robot=load_robot(args.robot),
                preset=NO_BACKLASH_PRESET,  # the committed figures' robot
                robot_seed=s,
                seed=s,
                out="",
                progress=False,
                quiet=True,
            )
            for k in rms:
                rms[k].append(res.stats[L[k]].pos_rms_mm * 1e3)
            red = reduction_pct(res.stats[L[BEFORE]], res.stats[L["mlp-structured"]])
            print(
                f"robot {s}: "
                + "  ".join(f"{k} {v[-1]:.1f} µm" for k, v in rms.items())
                + f"  | structured reduction x/y/φ {red['dx']:.1f}/{red['dy']:.1f}/{red['dphi']:.1f} %"
            )
        for k, v in rms.items():
            print(f"mean RMS |δxy| {k:<16} {np.mean(v):7.1f} µm")
        best = min(("mlp-structured", "mlp-pose"), key=lambda k: np.mean(rms[k]))
        print(
            f"best variant: {best}; ratio to paper+IDW: {np.mean(rms[best]) / np.mean(rms['paper']):.3f} (target <= 1/3)"
        )
        result.update(rms_um=rms, best=best, ratio_to_paper=float(np.mean(rms[best]) / np.mean(rms["paper"])))
    if args.json:
        from fourrrr.io.files import atomic_write_text

        atomic_write_text(args.json, json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
