"""Run every benchmark of the project and collect their figures.

Run: python benchmarks/run.py [--only NAME ...] [--out benchmarks/results.json]
Each ``bench_*.py`` here is a standalone script taking ``--json PATH``; this runs them one
after another (on this machine's cores, nothing else running) and merges their figures.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", help="benchmark names (e.g. sim kinematics); default: all")
    ap.add_argument("--out", default=str(HERE / "results.json"), help="merged figures (JSON)")
    args = ap.parse_args()
    scripts = sorted(HERE.glob("bench_*.py"))
    if args.only:
        scripts = [s for s in scripts if s.stem.removeprefix("bench_") in args.only]
    merged: dict[str, dict] = {}
    if args.only and Path(args.out).exists():  # a partial rerun updates those entries, keeps the rest
        merged = json.loads(Path(args.out).read_text())
    for script in scripts:
        name = script.stem.removeprefix("bench_")
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "r.json"
            print(f"== {name}", flush=True)
            t = time.perf_counter()
            proc = subprocess.run([sys.executable, str(script), "--json", str(out)], text=True)
            if proc.returncode != 0:
                print(f"benchmark {name} failed (exit {proc.returncode})", file=sys.stderr)
                return proc.returncode
            merged[name] = json.loads(out.read_text()) if out.exists() else {}
            merged[name]["_wall_s"] = round(time.perf_counter() - t, 2)
    from fourrrr.io.files import atomic_write_text

    atomic_write_text(args.out, json.dumps(merged, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
