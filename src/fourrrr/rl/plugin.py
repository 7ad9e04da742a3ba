"""The RL policy as a compensator of fourrrr: its model-file kind and its row in the study's tables,
registered from this layer through the compensation registry's plug-in entry point (``pyproject.toml``:
``[project.entry-points."fourrrr.plugins"] rl = "fourrrr.rl.plugin:register"``), so that no layer
below names this one."""

from __future__ import annotations

from pathlib import Path
from typing import Any

RL_METHOD = "rl"  # the study's and the report's key of the RL policies' row
RL_LABEL, RL_COLOUR = "ours: RL policy", "#8c564b"


def _from_payload(payload: dict, path: Path) -> Any:
    from fourrrr.rl.policy_file import from_payload

    return from_payload(payload, path)


def _schema() -> dict:
    from fourrrr.rl.schema import PAYLOAD_SCHEMA

    return PAYLOAD_SCHEMA


def register() -> None:
    """Register the ``rl-policy`` model-file kind and the RL method (trained apart, so no ``fit``)."""
    from fourrrr.compensation.registry import Kind, Method, register_kind, register_method
    from fourrrr.rl.policy import KIND

    register_kind(KIND, Kind(_from_payload, _schema))
    register_method(RL_METHOD, Method(RL_LABEL, RL_COLOUR))
