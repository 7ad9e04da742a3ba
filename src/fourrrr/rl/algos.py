"""The RL algorithms a policy can be trained with, rl-baselines3-zoo style: one table, name -> class.

An entry is an SB3-compatible algorithm class, or ``"module:Class"`` for one imported on first
use: stable-baselines3 itself (``import fourrrr.rl`` must not import it) and optional packages
such as sb3-contrib, which then only need to be installed to train with that entry. Adding an
algorithm is one line::

    from stable_baselines3 import SAC
    rl.ALGOS["MYSAC"] = SAC          # keys are upper case; RLTrainConfig(algorithm="mysac") finds it

What ``train`` does with a class follows from the class, not from its name: off-policy ones
(an ``OffPolicyAlgorithm``) get the replay buffer, hindsight twins and, for a SAC or TD3 family
member, the error-model critic; those with an ``ent_coef`` argument get ``RLTrainConfig.ent_coef``,
the other off-policy ones Gaussian action noise; on-policy ones a rollout length. A policy file
holds SAC, TD3 or PPO actors only (:data:`fourrrr.rl.actor.SQUASHED`).
"""

from __future__ import annotations

import importlib
import inspect
from typing import Any, cast

from fourrrr.errors import InputError, MissingDependencyError

__all__ = ["ALGOS", "algorithm_class", "has_parameter", "is_off_policy"]

#: Algorithm name (upper case) -> SB3-compatible class, or "module:Class" resolved on first use.
ALGOS: dict[str, type | str] = {
    "SAC": "stable_baselines3:SAC",
    "TD3": "stable_baselines3:TD3",
    "PPO": "stable_baselines3:PPO",
    "TQC": "sb3_contrib:TQC",  # optional: pip install sb3-contrib (trains; a policy file cannot hold its actor)
}


def algorithm_class(name: str) -> type:
    """The class of ``ALGOS[name.upper()]``, importing it if the entry is a string."""
    key = str(name).upper()
    if key not in ALGOS:
        raise InputError(f"algorithm must be one of {', '.join(ALGOS)}, got {name!r}")
    entry = ALGOS[key]
    if not isinstance(entry, str):
        return entry
    module, _, attr = entry.partition(":")
    try:
        return getattr(importlib.import_module(module), attr)
    except ImportError:
        package = module.split(".")[0].replace("_", "-")
        raise MissingDependencyError(f"algorithm {key} needs the {package} package (pip install {package})") from None


def is_off_policy(cls: type) -> bool:
    """Whether ``cls`` learns from a replay buffer (SB3's ``OffPolicyAlgorithm``)."""
    from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

    return issubclass(cls, OffPolicyAlgorithm)


def has_parameter(cls: type, name: str) -> bool:
    """Whether the constructor of ``cls`` takes ``name``."""
    params: Any = inspect.signature(cast(Any, cls).__init__).parameters
    return name in params
