"""Calibration benchmark: `fourrrr calibrate` on the paper's 48 poses (target ≤ 1 s), batched
compensation (target ≥ 100,000 target poses/s), and identification at 10^4 and 10^6 poses
(memory and time linear in the poses: the economy SVD of the (3m, 7n) stacked matrix); the same
figures for the shipped 3RRR (``3rrr-120``, 21 parameters; keys prefixed ``3rrr_``), its large
identification at the smallest size only.

Run: python benchmarks/bench_calibration.py [--json PATH] [--rows 10000 1000000]

Each large identification runs in a fresh child process on synthetic noisy rows (random targets
over the 120 mm square at phi = 0, commands from the nominal model, poses of a drawn robot's true
geometry plus the tracker's noise), so that its peak resident memory (``ru_maxrss``) is its own.
The child reports the wall time of ``identify(..., "ours")`` (the whole nonlinear fit) and of one
economy SVD of its stacked matrix (the linear-algebra stage), its peak RSS during the stage
(``VmHWM``, reset when the stage starts), the RSS it had then (imports and data) and the peak of the
arrays the stage allocated (tracemalloc); ``calibrate`` (the outlier test and the fit) runs at the
smallest size.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from fourrrr.calibration.outliers import POSE_SIGMA
from fourrrr.compensation import calibrate
from fourrrr.measure import LaserTracker, plan, run_campaign, write_csv
from fourrrr.model.description import PAPER_ROBOT, load_robot
from fourrrr.model.geometry import Geometry
from fourrrr.robots.presets import NO_BACKLASH_PRESET, PAPER_ANGLE_SIGMA_RAD, PAPER_LENGTH_SIGMA_MM, make_robot

ROBOTS = {PAPER_ROBOT: "", "3rrr-120": "3rrr_"}  # robot -> prefix of its figures' keys


def best_of(fn, repeat: int = 3) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def synthetic_rows(n: int, seed: int = 0, robot: str = PAPER_ROBOT) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """n noisy measured poses of a drawn robot of the description ``robot``: targets (n, 3), commands
    (n, chains), measured (n, 3) [mm, rad]."""
    from fourrrr.model import forward, inverse
    from fourrrr.model.geometry import random_errors

    desc = load_robot(robot)
    rng = np.random.default_rng(seed)
    half = desc.workspace.calibration_half_width_mm  # synthetic targets over the calibration plan's square
    targets = np.column_stack([rng.uniform(-half, half, n), rng.uniform(-half, half, n), np.zeros(n)])
    # of the paper's kind
    true = Geometry.from_errors(random_errors(rng, PAPER_ANGLE_SIGMA_RAD, PAPER_LENGTH_SIGMA_MM, desc.n_chains), desc)
    alpha = inverse(Geometry.nominal(desc), targets)
    measured = forward(true, alpha) + rng.standard_normal((n, 3)) * POSE_SIGMA
    return targets, alpha, measured


def _status_mb(field: str) -> float | None:
    """A memory figure of this process from /proc/self/status (VmRSS, VmHWM) [MiB], None without /proc."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) / 1024.0  # kB
    except OSError:
        pass
    return None


def _reset_peak() -> bool:
    """Reset this process's peak RSS (VmHWM) to its current RSS (Linux >= 4.0). ``ru_maxrss`` cannot
    be: it keeps the parent's RSS at the fork that started this child."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def _peak_mb() -> float:
    hwm = _status_mb("VmHWM")
    return hwm if hwm is not None else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def child(data: str, what: str, robot: str) -> None:
    """In a fresh process: load the rows of ``robot``, run one stage, print its figures as JSON."""
    from fourrrr.calibration import identify, stacked_jacobian
    from fourrrr.determinism import single_threaded
    from fourrrr.measure import parameter_scale, row_weights

    nominal = Geometry.nominal(load_robot(robot))
    z = np.load(data)
    t, a, m = z["targets"], z["alpha"], z["measured"]
    _reset_peak()
    out = {"poses": int(t.shape[0]), "rss_after_load_mb": _status_mb("VmRSS") or _peak_mb()}
    tracemalloc.start()  # numpy reports its arrays to tracemalloc: the stage's own peak, below the imports' RSS
    tic = time.perf_counter()
    if what == "identify":
        ident = identify(t, a, m, "ours", nominal=nominal)
        out["iterations"] = ident.iterations
    elif what == "svd":
        w = row_weights(t.shape[0])
        scale = parameter_scale(nominal.n_chains)
        mat = stacked_jacobian(nominal, m, weighted=True) * w[:, None] / scale[None, :]
        tic = time.perf_counter()
        single_threaded(lambda: np.linalg.svd(mat, full_matrices=False))()
    else:
        ident = calibrate(t, a, m, what, nominal).identification
        assert ident is not None and ident.screen is not None  # calibrate always screens
        out["dropped_rows"] = len(ident.screen.dropped)
    out["wall_s"] = time.perf_counter() - tic
    out["traced_peak_mb"] = tracemalloc.get_traced_memory()[1] / 2**20
    out["peak_rss_mb"] = _peak_mb()
    print(json.dumps(out))


def large(rows: list[int], robot: str = PAPER_ROBOT) -> dict[str, float]:
    results: dict[str, float] = {}
    prefix = ROBOTS[robot]
    with tempfile.TemporaryDirectory() as tmp:
        for n in rows:
            data = Path(tmp) / f"rows{n}.npz"
            t, a, m = synthetic_rows(n, robot=robot)
            np.savez(data, targets=t, alpha=a, measured=m)
            del t, a, m
            stages = ["identify", "svd"] + (["geometric"] if n == min(rows) else [])
            for what in stages:
                proc = subprocess.run(
                    [sys.executable, __file__, "--child", str(data), what, robot],
                    check=True,
                    capture_output=True,
                    text=True,
                )
                r = json.loads(proc.stdout.strip().splitlines()[-1])
                key = f"{prefix}{'calibrate_geometric' if what == 'geometric' else what}_{n}_poses"
                results[f"{key}_s"] = r["wall_s"]
                results[f"{key}_peak_rss_mb"] = r["peak_rss_mb"]
                results[f"{key}_rss_after_load_mb"] = r["rss_after_load_mb"]
                results[f"{key}_traced_peak_mb"] = r["traced_peak_mb"]
                if "iterations" in r:
                    results[f"{key}_iterations"] = r["iterations"]
            # what the full SVD's u alone would have asked for (before the economy SVD) [GiB]
            results[f"{prefix}full_svd_u_{n}_poses_gib"] = (3 * n) ** 2 * 8 / 2**30
    return results


def small(robot: str, n_targets: int) -> dict[str, float]:
    """The 48-pose figures of ``robot``: calibrate per method, the CLI, batched compensation."""
    prefix, desc = ROBOTS[robot], load_robot(robot)
    nominal = Geometry.nominal(desc)
    sim = make_robot(NO_BACKLASH_PRESET, seed=0, robot=desc)  # the committed figures' robot
    m = run_campaign(sim, LaserTracker(seed=1), plan("paper48", robot=desc), progress=False)
    results: dict[str, float] = {}
    for method in ("paper", "geometric", "geometric+idw"):
        results[f"{prefix}identify_{method}_s"] = best_of(
            lambda method=method: calibrate(m.targets, m.alpha_cmd, m.measured_poses, method, nominal)
        )
    with tempfile.TemporaryDirectory() as tmp:
        csv = Path(tmp) / "data.csv"
        write_csv(csv, m)
        cmd = [sys.executable, "-m", "fourrrr.cli", "calibrate", str(csv), "-o", str(Path(tmp) / "m.json")]
        cmd += [] if robot == PAPER_ROBOT else ["--robot", robot]
        results[f"{prefix}cli_calibrate_wall_s"] = best_of(lambda: subprocess.run(cmd, check=True, capture_output=True))
    rng = np.random.default_rng(0)
    half = desc.workspace.calibration_half_width_mm
    targets = np.column_stack(
        [rng.uniform(-half, half, n_targets), rng.uniform(-half, half, n_targets), np.zeros(n_targets)]
    )
    for method in ("geometric", "geometric+idw"):
        comp = calibrate(m.targets, m.alpha_cmd, m.measured_poses, method, nominal)
        results[f"{prefix}compensate_{method}_poses_per_s"] = n_targets / best_of(
            lambda comp=comp: comp.command(targets)
        )
    return results


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the figures to this file")
    ap.add_argument("--n-targets", type=int, default=100_000)
    ap.add_argument(
        "--rows",
        type=int,
        nargs="*",
        default=[10_000, 1_000_000],
        help="poses of the large identifications (default: 10^4 and 10^6; none: skip them)",
    )
    ap.add_argument("--child", nargs=3, metavar=("DATA", "STAGE", "ROBOT"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(*args.child)
        return
    results: dict[str, float] = {}
    for robot in ROBOTS:
        results.update(small(robot, args.n_targets))
    if args.rows:
        results.update(large(sorted(args.rows)))
        results.update(large([min(args.rows)], "3rrr-120"))
    print(f"{'figure':<48}{'value':>14}")
    for k, v in results.items():
        print(f"{k:<48}{v:>14.4g}")
    if args.json:
        from fourrrr.io.files import atomic_write_text

        atomic_write_text(args.json, json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
