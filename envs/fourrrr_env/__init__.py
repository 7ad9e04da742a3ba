"""Gymnasium environments of the calibration testbed: ``FourRRR-v0`` (the paper's 4RRR) and
``PlanarRRR-v0`` (any planar n-RRR, ``robot=`` a robot description file, shipped name or description).

Importing this package (or ``fourrrr``) registers both with Gymnasium, once and cheaply: the entry
points are strings, so neither the env modules, pymunk, nor any learning library (torch,
stable-baselines3) is imported until ``gymnasium.make`` builds an env. Without gymnasium installed,
importing this package does nothing. The registration itself is ``fourrrr.register_env`` (one
definition of the ids and entry points).

    import fourrrr, gymnasium as gym
    env = gym.make("FourRRR-v0")              # or gym.make("fourrrr_env:FourRRR-v0")
    env = gym.make("PlanarRRR-v0", robot="3rrr-120")
"""

from __future__ import annotations

from fourrrr import ENV_ENTRY_POINT as ENTRY_POINT
from fourrrr import ENV_ID, PLANAR_ENV_ENTRY_POINT, PLANAR_ENV_ID
from fourrrr import register_env as register_envs

__all__ = [
    "ENTRY_POINT",
    "ENV_ID",
    "FourRRREnv",
    "PLANAR_ENV_ENTRY_POINT",
    "PLANAR_ENV_ID",
    "PlanarRRREnv",
    "register_envs",
]


def __getattr__(name: str):
    if name == "FourRRREnv":  # lazy: the env modules import gymnasium, numpy, fourrrr
        from fourrrr_env.env import FourRRREnv

        return FourRRREnv
    if name == "PlanarRRREnv":
        from fourrrr_env.planar import PlanarRRREnv

        return PlanarRRREnv
    raise AttributeError(f"module 'fourrrr_env' has no attribute {name!r}")


register_envs()
