"""Gymnasium environment of the 4RRR calibration testbed: ``FourRRR-v0``.

Importing this package (or ``fourrrr``) registers ``FourRRR-v0`` with Gymnasium, once and
cheaply: the entry point is a string, so neither the env module, pymunk, nor any learning
library (torch, stable-baselines3) is imported until ``gymnasium.make`` builds an env.
Without gymnasium installed, importing this package does nothing.

    import fourrrr, gymnasium as gym
    env = gym.make("FourRRR-v0")              # or gym.make("fourrrr_env:FourRRR-v0")
"""

from __future__ import annotations

ENV_ID = "FourRRR-v0"
ENTRY_POINT = "fourrrr_env.env:FourRRREnv"

__all__ = ["ENV_ID", "ENTRY_POINT", "FourRRREnv", "register_envs"]


def register_envs() -> bool:
    """Register ``FourRRR-v0`` unless it already is; False when gymnasium is not installed."""
    try:
        import gymnasium
    except ImportError:
        return False
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point=ENTRY_POINT)
    return True


def __getattr__(name: str):
    if name == "FourRRREnv":  # lazy: the env module imports gymnasium, numpy, fourrrr
        from fourrrr_env.env import FourRRREnv

        return FourRRREnv
    raise AttributeError(f"module 'fourrrr_env' has no attribute {name!r}")


register_envs()
