#!/usr/bin/env python
"""Throughput of the Gymnasium env FourRRR-v0 with the pymunk and the analytic robot, in env steps/s.

    python benchmarks/bench_env.py [--steps 2000] [--repeat 3] [--json PATH]

Paper preset (non-geometric errors on), base compensator "none", 50-step episodes with their
resets counted in, uniform random actions (seeded), best of ``--repeat`` runs. Also reported:
the time of one reset, how far the pymunk pose is from the analytic one for the same
commands (the simulator's accuracy inside the env), and whether two envs with the same
seed agree bit for bit.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time

import gymnasium as gym
import numpy as np

import fourrrr  # noqa: F401  (registers FourRRR-v0)

TARGET_STEPS_PER_S = 500  # pymunk, the target


def _actions(n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, (n, 4)).astype(np.float32)


def throughput(backend: str, steps: int, repeat: int, seed: int) -> dict:
    env = gym.make("FourRRR-v0", backend=backend)
    acts = _actions(steps, seed)
    best = math.inf
    for _ in range(repeat):
        env.reset(seed=seed)
        t0 = time.perf_counter()
        for a in acts:
            if env.step(a)[3]:
                env.reset()
        best = min(best, time.perf_counter() - t0)
    t0 = time.perf_counter()
    n_resets = 20
    for k in range(n_resets):
        env.reset(seed=k)
    reset_ms = (time.perf_counter() - t0) / n_resets * 1e3
    return {
        "backend": backend,
        "steps": steps,
        "steps_per_s": steps / best,
        "ms_per_step": best / steps * 1e3,
        "reset_ms": reset_ms,
    }


def accuracy(steps: int, seed: int) -> dict:
    """Max |pose_pymunk - pose_analytic| over an episode sequence with the same seeds and actions."""
    envs = {b: gym.make("FourRRR-v0", backend=b, episode_length=steps) for b in ("pymunk", "analytic")}
    for e in envs.values():
        e.reset(seed=seed)
    dxy, dphi = 0.0, 0.0
    for a in _actions(steps, seed + 1):
        p = {b: e.step(a)[4]["true_pose"] for b, e in envs.items()}
        d = p["pymunk"] - p["analytic"]
        dxy, dphi = max(dxy, math.hypot(d[0], d[1])), max(dphi, abs(d[2]))
    return {"steps": steps, "max_dxy_mm": dxy, "max_dphi_rad": dphi}


def determinism(backend: str, steps: int, seed: int) -> bool:
    envs = [gym.make("FourRRR-v0", backend=backend, episode_length=steps) for _ in range(2)]
    outs = [e.reset(seed=seed) for e in envs]
    same = np.array_equal(outs[0][0], outs[1][0])
    for a in _actions(steps, seed):
        (o1, r1, _, _, i1), (o2, r2, _, _, i2) = (e.step(a) for e in envs)
        same &= np.array_equal(o1, o2) and r1 == r2 and all(np.array_equal(i1[k], i2[k]) for k in i1)
    return bool(same)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000, help="env steps per timed run (default 2000)")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs per backend, best counts (default 3)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", metavar="PATH", help="also write the numbers as JSON here")
    args = ap.parse_args()

    rows = [throughput(b, args.steps, args.repeat, args.seed) for b in ("pymunk", "analytic")]
    acc = accuracy(200, args.seed)
    det = {b: determinism(b, 50, args.seed) for b in ("pymunk", "analytic")}

    print(
        f"FourRRR-v0, preset paper, 50-step episodes (resets included), random actions; "
        f"python {platform.python_version()}, {os.cpu_count()} CPUs"
    )
    print(f"{'backend':>9} {'steps/s':>9} {'ms/step':>8} {'reset ms':>9} {'same seed == ':>13}")
    for r in rows:
        print(
            f"{r['backend']:>9} {r['steps_per_s']:9.0f} {r['ms_per_step']:8.3f} {r['reset_ms']:9.2f} "
            f"{str(det[r['backend']]):>13}"
        )
    pym = rows[0]["steps_per_s"]
    print(
        f"pymunk target {TARGET_STEPS_PER_S} steps/s: {'met' if pym >= TARGET_STEPS_PER_S else 'NOT met'} ({pym:.0f})"
    )
    print(
        f"pymunk vs analytic pose over {acc['steps']} steps: max |dxy| {acc['max_dxy_mm']:.2e} mm, "
        f"max |dphi| {acc['max_dphi_rad']:.2e} rad"
    )
    if args.json:
        from fourrrr.io.files import atomic_write_text

        doc = {
            "config": {
                "steps": args.steps,
                "repeat": args.repeat,
                "seed": args.seed,
                "python": platform.python_version(),
                "cpus": os.cpu_count(),
                "platform": sys.platform,
            },
            "throughput": rows,
            "accuracy": acc,
            "deterministic": det,
            "target_steps_per_s": TARGET_STEPS_PER_S,
        }
        atomic_write_text(args.json, json.dumps(doc, indent=2))


if __name__ == "__main__":
    main()
