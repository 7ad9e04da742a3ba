"""Gymnasium environments of the calibration testbed: ``FourRRR-v0`` (the paper's 4RRR) and
``PlanarRRR-v0`` (any planar n-RRR, ``robot=`` a robot description file, shipped name or description).

Importing this package (or ``fourrrr``) registers both with Gymnasium, once and cheaply: the entry
points are strings, so neither the env modules, pymunk, nor any learning library (torch,
stable-baselines3) is imported until ``gymnasium.make`` builds an env. Without gymnasium installed,
importing this package does nothing. ``import fourrrr`` registers them too, through this package's
``fourrrr.envs`` entry point (``pyproject.toml``), so the library never names the envs.

    import fourrrr, gymnasium as gym
    env = gym.make("FourRRR-v0")              # or gym.make("fourrrr_env:FourRRR-v0")
    env = gym.make("PlanarRRR-v0", robot="3rrr-120")
"""

from __future__ import annotations

ENV_ID = "FourRRR-v0"  # the paper's 4RRR
ENTRY_POINT = "fourrrr_env.env:FourRRREnv"
PLANAR_ENV_ID = "PlanarRRR-v0"  # any planar n-RRR (robot=)
PLANAR_ENV_ENTRY_POINT = "fourrrr_env.planar:PlanarRRREnv"
#: Every env id and its entry point.
ENVS = {ENV_ID: ENTRY_POINT, PLANAR_ENV_ID: PLANAR_ENV_ENTRY_POINT}
#: Every env id and its vector entry point (``gym.make_vec(id, num_envs=N)``: N robots as one batch;
#: ``workers=W``: in W processes).
VECTOR_ENTRY_POINTS = {
    ENV_ID: "fourrrr_env.sharded:four_rrr_vector",
    PLANAR_ENV_ID: "fourrrr_env.sharded:planar_rrr_vector",
}
TASK_EPISODE_STEPS = 50  # the registered tasks' max_episode_steps: the envs' default episode_length [steps]
#: The task variants (issue 26): id -> (the env id it is, its fixed options). Registered with
#: ``max_episode_steps``; docs/environment.md gives each its floors (benchmarks/bench_tasks.py).
TASKS = {
    "FourRRR-Backlash-v0": (ENV_ID, {"preset": "paper"}),  # the paper preset: its dead band moves the platform
    "ThreeRRR-v0": (PLANAR_ENV_ID, {"robot": "3rrr-120"}),  # the non-redundant 3RRR
    # the robot expands with the hall's temperature; the last reading is observed, to follow it
    "FourRRR-Drift-v0": (ENV_ID, {"drift": "thermal", "observe_error": True}),
}

__all__ = [
    "ENTRY_POINT",
    "ENVS",
    "ENV_ID",
    "FourRRREnv",
    "PLANAR_ENV_ENTRY_POINT",
    "PLANAR_ENV_ID",
    "PlanarRRREnv",
    "TASKS",
    "TASK_EPISODE_STEPS",
    "VECTOR_ENTRY_POINTS",
    "register_envs",
]


def register_envs() -> bool:
    """Register ``FourRRR-v0`` and ``PlanarRRR-v0`` unless they already are (so re-registering never
    warns); False without gymnasium. ``import fourrrr`` calls it through its entry point."""
    try:
        import gymnasium
    except ImportError:
        return False
    for env_id, entry_point in ENVS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point, vector_entry_point=VECTOR_ENTRY_POINTS[env_id])
    for task_id, (base_id, kwargs) in TASKS.items():
        if task_id not in gymnasium.registry:
            gymnasium.register(
                id=task_id,
                entry_point=ENVS[base_id],
                vector_entry_point=VECTOR_ENTRY_POINTS[base_id],
                kwargs=dict(kwargs),
                max_episode_steps=TASK_EPISODE_STEPS,
            )
    return True


def __getattr__(name: str):
    if name == "FourRRREnv":  # lazy: the env modules import gymnasium, numpy, fourrrr
        from fourrrr_env.env import FourRRREnv

        return FourRRREnv
    if name == "PlanarRRREnv":
        from fourrrr_env.planar import PlanarRRREnv

        return PlanarRRREnv
    raise AttributeError(f"module 'fourrrr_env' has no attribute {name!r}")


register_envs()
