"""Gymnasium environment of the 4RRR calibration testbed: ``FourRRR-v0``.

Importing this package (or ``fourrrr``) registers ``FourRRR-v0`` with Gymnasium, once and
cheaply: the entry point is a string, so neither the env module, pymunk, nor any learning
library (torch, stable-baselines3) is imported until ``gymnasium.make`` builds an env.
Without gymnasium installed, importing this package does nothing. The registration itself is
``fourrrr.register_env`` (one definition of the id and entry point).

    import fourrrr, gymnasium as gym
    env = gym.make("FourRRR-v0")              # or gym.make("fourrrr_env:FourRRR-v0")
"""

from __future__ import annotations

from fourrrr import ENV_ENTRY_POINT as ENTRY_POINT
from fourrrr import ENV_ID
from fourrrr import register_env as register_envs

__all__ = ["ENV_ID", "ENTRY_POINT", "FourRRREnv", "register_envs"]


def __getattr__(name: str):
    if name == "FourRRREnv":  # lazy: the env module imports gymnasium, numpy, fourrrr
        from fourrrr_env.env import FourRRREnv

        return FourRRREnv
    raise AttributeError(f"module 'fourrrr_env' has no attribute {name!r}")


register_envs()
