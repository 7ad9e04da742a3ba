#!/usr/bin/env python
"""Throughput of the Gymnasium envs with the pymunk and the analytic robot, in env steps/s:
``FourRRR-v0`` (the paper's 4RRR) and ``PlanarRRR-v0`` on the shipped 3RRR and asymmetric 4RRR.

    python benchmarks/bench_env.py [--steps 2000] [--repeat 3] [--robots paper-4rrr 3rrr-120 4rrr-asym] [--json PATH]

Paper preset (non-geometric errors on; for another robot its errors drawn with the paper's
tolerances), base compensator "none", 50-step episodes with their resets counted in, uniform
random actions (seeded), best of ``--repeat`` runs. Also reported per robot: the time of one
reset, how far the pymunk pose is from the analytic one for the same commands (the simulator's
accuracy inside the env), and whether two envs with the same seed agree bit for bit. The issue's
target: >= 500 steps/s with pymunk, for the 3RRR and the 4RRR.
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

import fourrrr  # noqa: F401  (registers FourRRR-v0 and PlanarRRR-v0)
from fourrrr.model.description import PAPER_ROBOT, ROBOT_FILES

TARGET_STEPS_PER_S = 500  # pymunk, the target, for each robot
ROBOTS = (PAPER_ROBOT, "3rrr-120", "4rrr-asym")


def make_env(robot: str, **kwargs):
    """FourRRR-v0 for the paper's robot, else PlanarRRR-v0 of ``robot``."""
    if robot == PAPER_ROBOT:
        return gym.make("FourRRR-v0", **kwargs)
    return gym.make("PlanarRRR-v0", robot=robot, **kwargs)


def _actions(count: int, n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, (count, n)).astype(np.float32)


def throughput(robot: str, backend: str, steps: int, repeat: int, seed: int) -> dict:
    env = make_env(robot, backend=backend)
    acts = _actions(steps, env.action_space.shape[0], seed)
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
        "robot": robot,
        "backend": backend,
        "steps": steps,
        "steps_per_s": steps / best,
        "ms_per_step": best / steps * 1e3,
        "reset_ms": reset_ms,
    }


def accuracy(robot: str, steps: int, seed: int) -> dict:
    """Max |pose_pymunk - pose_analytic| over an episode sequence with the same seeds and actions."""
    envs = {b: make_env(robot, backend=b, episode_length=steps) for b in ("pymunk", "analytic")}
    for e in envs.values():
        e.reset(seed=seed)
    dxy, dphi = 0.0, 0.0
    for a in _actions(steps, envs["pymunk"].action_space.shape[0], seed + 1):
        p = {b: e.step(a)[4]["true_pose"] for b, e in envs.items()}
        d = p["pymunk"] - p["analytic"]
        dxy, dphi = max(dxy, math.hypot(d[0], d[1])), max(dphi, abs(d[2]))
    return {"robot": robot, "steps": steps, "max_dxy_mm": dxy, "max_dphi_rad": dphi}


def determinism(robot: str, backend: str, steps: int, seed: int) -> bool:
    envs = [make_env(robot, backend=backend, episode_length=steps) for _ in range(2)]
    outs = [e.reset(seed=seed) for e in envs]
    same = np.array_equal(outs[0][0], outs[1][0])
    for a in _actions(steps, envs[0].action_space.shape[0], seed):
        (o1, r1, _, _, i1), (o2, r2, _, _, i2) = (e.step(a) for e in envs)
        same &= np.array_equal(o1, o2) and r1 == r2 and all(np.array_equal(i1[k], i2[k]) for k in i1)
    return bool(same)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000, help="env steps per timed run (default 2000)")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs per backend, best counts (default 3)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--robots", nargs="+", default=list(ROBOTS), choices=sorted(ROBOT_FILES), help="shipped robots")
    ap.add_argument("--json", metavar="PATH", help="also write the numbers as JSON here")
    args = ap.parse_args()

    backends = ("pymunk", "analytic")
    rows = [throughput(r, b, args.steps, args.repeat, args.seed) for r in args.robots for b in backends]
    acc = [accuracy(r, 200, args.seed) for r in args.robots]
    det = {f"{r}/{b}": determinism(r, b, 50, args.seed) for r in args.robots for b in backends}

    print(
        f"FourRRR-v0 (paper-4rrr) and PlanarRRR-v0, preset paper-no-backlash (their default), 50-step episodes (resets included), "
        f"random actions; python {platform.python_version()}, {os.cpu_count()} CPUs"
    )
    print(f"{'robot':>11} {'backend':>9} {'steps/s':>9} {'ms/step':>8} {'reset ms':>9} {'same seed == ':>13}")
    for r in rows:
        print(
            f"{r['robot']:>11} {r['backend']:>9} {r['steps_per_s']:9.0f} {r['ms_per_step']:8.3f} "
            f"{r['reset_ms']:9.2f} {str(det[r['robot'] + '/' + r['backend']]):>13}"
        )
    for r in (r for r in rows if r["backend"] == "pymunk"):
        pym = r["steps_per_s"]
        verdict = "met" if pym >= TARGET_STEPS_PER_S else "NOT met"
        print(f"{r['robot']}: pymunk target {TARGET_STEPS_PER_S} steps/s: {verdict} ({pym:.0f})")
    for a in acc:
        print(
            f"{a['robot']}: pymunk vs analytic pose over {a['steps']} steps: max |dxy| {a['max_dxy_mm']:.2e} mm, "
            f"max |dphi| {a['max_dphi_rad']:.2e} rad"
        )
    if args.json:
        from fourrrr.io.files import atomic_write_text

        doc = {
            "config": {
                "steps": args.steps,
                "repeat": args.repeat,
                "seed": args.seed,
                "robots": args.robots,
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
