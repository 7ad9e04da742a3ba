"""RL for every robot of the study (``fourrrr report --rl``): one job per robot trains a policy on
top of that robot's structured residual MLP and evaluates it like every other method.

The job is self-contained: it measures the robot's campaign and fits its residual MLP again (the
same seeds as ``run_story``, so the same model, bit for bit), trains the policy on that robot
(``rl.RLTrainConfig.robot_seed``) and scores it on the robot's P1..P8, approached from home as
``story.evaluate`` does. It reads no file; the result has the shape of :func:`jobs.job_rl`'s, so
the statistics and the report treat a policy trained here like a policy found in ``models/``.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from fourrrr.studies.config import JobConfig

RL_TRAINED_POLICY = "trained in the study"  # the ``policy`` field of a result of this job


def job_rl_train(cfg: JobConfig, robot_seed, seed: int) -> dict:
    """Train and evaluate one robot's policy (``cfg``: the study's job config, with ``rl_steps``)."""
    from fourrrr.calibration.sensitivity import workspace_grid
    from fourrrr.compensation.registry import LEARNED_METHODS
    from fourrrr.compensation.residual_mlp import MLPTrainConfig
    from fourrrr.measure import LaserTracker, plan_approaches, run_campaign
    from fourrrr.measure import plan as named_plan
    from fourrrr.rl.policy import policy_compensator
    from fourrrr.rl.training import RLTrainConfig, train
    from fourrrr.studies import story as pipeline
    from fourrrr.studies.jobs import FromHome, evaluate_map, job_description, metrics_dict, robot_of_job

    t = time.perf_counter()
    desc = job_description(cfg)
    robot = robot_of_job(cfg, robot_seed, seed)
    m = run_campaign(
        robot,
        LaserTracker(seed=[seed, 1]),
        named_plan(cfg.plan, robot=desc),
        progress=False,
        approach_from=plan_approaches(cfg.plan, robot=desc),
    )
    base = pipeline.fit_all(
        m,
        MLPTrainConfig.of(cfg.training, variant="structured", seed=seed),
        MLPTrainConfig.of(cfg.training, variant="pose", seed=seed),
        robot=desc,
    )[LEARNED_METHODS["structured"]]
    with tempfile.TemporaryDirectory(prefix="fourrrr-rl-") as tmp:
        base_file = Path(tmp) / "base.json"
        base.save(base_file)
        tcfg = RLTrainConfig(
            total_timesteps=cfg.rl_steps,
            seed=seed,
            robot=desc,
            preset=cfg.preset,
            robot_seed=robot_seed,
            backend=cfg.backend,
            threads=1,
            progress=False,
        )
        model, trained_base, info = train(base_file, tcfg)
        policy = policy_compensator(model, trained_base, tcfg.action_scale_rad, {"env_options": tcfg.env_options()})
    comp = FromHome(policy)
    held = pipeline.evaluate(robot_of_job(cfg, robot_seed, seed), comp, seed=seed)["true"]
    mp = None
    if robot_seed is None:  # the featured robot's maps carry the RL panel too
        grid = workspace_grid(cfg.map_grid, cfg.map_half_width_mm)
        mp = evaluate_map(robot_of_job(cfg, robot_seed, seed), comp, grid, seed)
    return {
        "policy": RL_TRAINED_POLICY,
        "robot_seed": robot_seed,
        "seed": seed,
        "errors": held,
        "stats": metrics_dict(held),
        "map": mp,
        "map_error": None,
        "error": None,
        "measurements": int(info["measurements"]),
        "train_s": float(info["train_s"]),
        "wall_s": time.perf_counter() - t,
    }
