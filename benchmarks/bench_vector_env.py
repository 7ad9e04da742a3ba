#!/usr/bin/env python
"""Throughput of the vector env, ``gym.make_vec("FourRRR-v0", num_envs=N, vectorization_mode="vector_entry_point")``,
against one ``gym.make`` env, in robot steps per second (issue 26).

    python benchmarks/bench_vector_env.py [--num-envs 1 16 64 256 1024] [--steps 20000] [--repeat 3] [--workers 2]
                                          [--json PATH]

Paper preset, analytic backend, base compensator "none", 50-step episodes with their autoresets
counted in, uniform random actions (seeded), best of ``--repeat`` runs of about ``--steps`` robot
steps each; the single env's rate (same backend, resets included) is measured in the same run, so
the speed-up compares like with like on this machine. Also: the pymunk backend's looped vector env
at N = 16, and the largest difference between the vector env and N single envs
(``SyncVectorEnv``) over two episodes at N = 16. With ``--workers W`` > 1 (default 2) the sizes of
64 robots and more are measured again with ``workers=W`` (the rows in W processes, sharded.py). The
issue's aim: >= 50,000 steps/s at N = 256 (the faster form counts), >= 10x the single env. The
batched solve runs compiled where numba is installed (the ``fast`` extra); the numpy path is measured
at N = 256 beside it.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import time

import gymnasium as gym
import numpy as np
from bench_env import throughput
from common import machine, write_json

import fourrrr  # noqa: F401  (registers FourRRR-v0 and its vector entry point)
from fourrrr.model.description import PAPER_ROBOT
from fourrrr_env import TASK_EPISODE_STEPS

AIM_STEPS_PER_S = 50_000  # at N = 256, analytic backend [robot steps/s]
AIM_NUM_ENVS = 256  # robots of the aim's batch [-]
AIM_SPEEDUP = 10.0  # over one gym.make env [-]


def vector_rate(
    num_envs: int, backend: str, steps: int, repeat: int, seed: int, workers: int = 1, compiled: bool = True
) -> dict:
    """Robot steps/s of a vector env of ``num_envs`` robots in ``workers`` processes, whether it
    batched them, and whether its batched solve ran compiled (``compiled=False``: the numpy path)."""
    envs = gym.make_vec(
        "FourRRR-v0", num_envs=num_envs, vectorization_mode="vector_entry_point", backend=backend, workers=workers
    )
    if not compiled:  # the numpy path, for the comparison row (one process: its batch is here)
        envs.unwrapped._batch.kernel = False
    batches = max(2 * TASK_EPISODE_STEPS, steps // num_envs)  # two episodes at least: every row's resets count
    acts = np.random.default_rng(seed).uniform(-1, 1, (min(batches, 500), *envs.action_space.shape))
    best = math.inf
    for _ in range(repeat):
        envs.reset(seed=seed)
        t0 = time.perf_counter()
        for k in range(batches):
            envs.step(acts[k % len(acts)])
        best = min(best, time.perf_counter() - t0)
    batched = bool(envs.unwrapped.batched)
    envs.close()
    return {
        "num_envs": num_envs,
        "backend": backend,
        "workers": workers,
        "batched": batched,
        "compiled": bool(envs.unwrapped.compiled),
        "steps_per_s": batches * num_envs / best,
    }


def equality(num_envs: int, seed: int) -> dict:
    """Largest |vector - sync| of the rewards and the poses over two episodes and an autoreset, and
    whether the observations and flags are identical."""
    kw = {"backend": "analytic", "episode_length": 50}
    vec = gym.make_vec("FourRRR-v0", num_envs=num_envs, vectorization_mode="vector_entry_point", **kw)
    sync = gym.make_vec("FourRRR-v0", num_envs=num_envs, vectorization_mode="sync", **kw)
    (ov, _), (os_, _) = vec.reset(seed=seed), sync.reset(seed=seed)
    same = bool(np.array_equal(ov, os_))
    d_reward = d_pose = 0.0
    rng = np.random.default_rng(seed)
    for _ in range(2 * 51):
        a = rng.uniform(-1, 1, vec.action_space.shape)
        (o1, r1, te1, tr1, i1), (o2, r2, te2, tr2, i2) = vec.step(a), sync.step(a)
        same &= bool(np.array_equal(o1, o2) and np.array_equal(te1, te2) and np.array_equal(tr1, tr2))
        d_reward = max(d_reward, float(np.max(np.abs(r1 - r2))))
        d_pose = max(d_pose, float(np.max(np.abs(i1["true_pose"][:, :2] - i2["true_pose"][:, :2]))))
    return {"num_envs": num_envs, "obs_flags_identical": same, "max_reward_diff": d_reward, "max_pose_diff_mm": d_pose}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--num-envs", type=int, nargs="+", default=[1, 16, 64, 256, 1024])
    ap.add_argument("--steps", type=int, default=20_000, help="robot steps per timed run (default 20000)")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs, the best counts (default 3)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--workers", type=int, default=min(2, os.cpu_count() or 1), help="processes of the sharded rows (default: 2)"
    )
    ap.add_argument("--json", metavar="PATH", help="also write the numbers as JSON here")
    args = ap.parse_args()

    single = throughput(PAPER_ROBOT, "analytic", 2000, args.repeat, args.seed)["steps_per_s"]  # bench_env's row
    rows = [vector_rate(n, "analytic", args.steps, args.repeat, args.seed) for n in args.num_envs]
    if args.workers > 1:  # the same robots in several processes (envs/fourrrr_env/sharded.py)
        many = [n for n in args.num_envs if n >= 64]  # below, the pipes' cost is most of a step
        rows += [vector_rate(n, "analytic", args.steps, args.repeat, args.seed, args.workers) for n in many]
    numpy_path = vector_rate(AIM_NUM_ENVS, "analytic", args.steps, args.repeat, args.seed, compiled=False)
    pymunk = vector_rate(16, "pymunk", 2000, 1, args.seed)
    eq = equality(16, args.seed)
    print(
        f"FourRRR-v0 vector env, preset paper-no-backlash (its default), 50-step episodes (autoresets included), random actions; "
        f"python {platform.python_version()}, {os.cpu_count()} CPUs"
    )
    print(f"single gym.make env, analytic: {single:,.0f} steps/s")
    print(f"{'N':>5} {'backend':>9} {'form':>8} {'workers':>8} {'steps/s':>9} {'x single':>9}")
    for r in [*rows, numpy_path, pymunk]:
        form = ("compiled" if r["compiled"] else "batched") if r["batched"] else "looped"
        print(
            f"{r['num_envs']:>5} {r['backend']:>9} {form:>8} {r['workers']:>8} {r['steps_per_s']:9,.0f} "
            f"{r['steps_per_s'] / single:9.1f}"
        )
    at_aim = [r for r in rows if r["num_envs"] == AIM_NUM_ENVS] or rows
    big = max(at_aim, key=lambda r: (r["num_envs"], r["steps_per_s"]))  # the aim's N, its faster form
    print(
        f"aim at N = {big['num_envs']} ({big['workers']} process(es)): >= {AIM_STEPS_PER_S:,} steps/s "
        f"{'met' if big['steps_per_s'] >= AIM_STEPS_PER_S else 'NOT met'} ({big['steps_per_s']:,.0f}); "
        f">= {AIM_SPEEDUP:.0f}x single {'met' if big['steps_per_s'] >= AIM_SPEEDUP * single else 'NOT met'}"
    )
    print(
        f"vs {eq['num_envs']} single envs: observations and flags identical: {eq['obs_flags_identical']}; "
        f"max |reward diff| {eq['max_reward_diff']:.1e}, max |pose diff| {eq['max_pose_diff_mm']:.1e} mm"
    )
    if args.json:
        doc = {
            "config": machine(
                steps=args.steps,
                repeat=args.repeat,
                seed=args.seed,
            ),
            "single_steps_per_s": single,
            "throughput": rows,
            "numpy_path": numpy_path,
            "pymunk": pymunk,
            "equality": eq,
            "aim_steps_per_s": AIM_STEPS_PER_S,
            "aim_num_envs": AIM_NUM_ENVS,
            "aim_speedup": AIM_SPEEDUP,
        }
        write_json(args.json, doc)


if __name__ == "__main__":
    main()
