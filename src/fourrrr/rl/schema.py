"""The JSON Schema of an ``rl-policy`` file's payload (checked before anything is built from it)."""

from __future__ import annotations

from dataclasses import fields
from typing import Any

from fourrrr.rl.actor import SQUASHED, WEIGHTS_FORMAT
from fourrrr.rl.actor import architecture_schema as actor_architecture_schema
from fourrrr.rl.config import MAX_ACTION_SCALE_RAD, MAX_DOMAIN_HALF_WIDTH_MM, RLTrainConfig
from fourrrr.rl.spaces import OBS_NORMALISATION_VERSION

__all__ = ["MAX_ACTION_SCALE_RAD", "MAX_DOMAIN_HALF_WIDTH_MM", "MAX_FILE_PHI_HALF_RANGE_DEG", "PAYLOAD_SCHEMA"]

# (wider than the env's MAX_PHI_HALF_RANGE_DEG: a file may come from another env or a real cell)
MAX_FILE_PHI_HALF_RANGE_DEG = 180.0  # training phi range a policy file may state [deg]
_HEX64 = {"type": "string", "pattern": "^[0-9a-f]{64}$"}
_TEXT = {"type": "string", "maxLength": 4096}
_COUNT = {"type": "integer", "minimum": 0}


def _sidecar_name(suffix: str) -> dict:
    """A file name beside the JSON as ``write_model_file`` makes them: ``<stem>-<sha16><suffix>``."""
    return {
        "type": "string",
        "maxLength": 255,
        "pattern": r"^[A-Za-z0-9_.+-]+-[0-9a-f]{16}" + suffix.replace(".", r"\.") + "$",
    }


def _training_schema() -> dict:
    """The ``training`` metadata: :class:`RLTrainConfig`'s saved fields, each of its type."""

    def kind(value: Any) -> dict:
        if isinstance(value, bool):
            return {"type": "boolean"}
        if isinstance(value, int):
            return {"type": "integer"}
        if isinstance(value, float):
            return {"type": "number"}
        if isinstance(value, str):
            return _TEXT
        if isinstance(value, tuple):
            return {"type": "array", "maxItems": 64, "items": {"type": "integer"}}
        return {"type": ["string", "null"], "maxLength": 4096}

    def field_kind(f: Any) -> dict:
        default = getattr(RLTrainConfig, f.name, None)
        if default is None and "float" in str(f.type):  # an optional number (None: the robot's own)
            return {"type": ["number", "null"]}
        if default is None and "int" in str(f.type):  # an optional count or seed (None: the embedded robot)
            return {"type": ["integer", "null"]}
        return kind(default)

    props = {f.name: field_kind(f) for f in fields(RLTrainConfig)}
    return {"type": "object", "additionalProperties": False, "properties": props}


def _payload_schema() -> dict:
    env_options = {
        "type": "object",
        "additionalProperties": False,
        "properties": {
            "preset": _TEXT,
            "backend": {"enum": ["pymunk", "analytic"]},
            "action_scale_rad": {"type": "number", "exclusiveMinimum": 0, "maximum": MAX_ACTION_SCALE_RAD},
            "reward_scale_mm": {"type": "number", "exclusiveMinimum": 0},
            "reward_shape": {"enum": ["linear", "squared", "quadratic"]},
            "episode_length": {"type": "integer", "minimum": 1},
            "workspace_half_width_mm": {"type": "number", "exclusiveMinimum": 0, "maximum": MAX_DOMAIN_HALF_WIDTH_MM},
            "phi_half_range_deg": {"type": "number", "minimum": 0, "maximum": MAX_FILE_PHI_HALF_RANGE_DEG},
            "drift": {"enum": ["none", "thermal"]},
            "observe_error": {"type": "boolean"},
        },
    }
    return {
        "type": "object",
        "additionalProperties": False,
        "required": [
            "algorithm",
            "architecture",
            "weights_file",
            "weights_sha256",
            "weights_format",
            "base_file",
            "base_payload_sha256",
            "obs_normalisation_version",
            "action_scale_rad",
        ],
        "dependentRequired": {
            "training_zip_file": ["training_zip_sha256"],
            "training_zip_sha256": ["training_zip_file"],
        },
        "properties": {
            "algorithm": {"enum": list(SQUASHED)},  # the actors a file can hold
            "architecture": actor_architecture_schema(),
            "weights_file": _sidecar_name(".pt"),
            "weights_sha256": _HEX64,
            "weights_format": {"const": WEIGHTS_FORMAT},
            # the SB3 zip, for resuming training only: load never opens it
            "training_zip_file": _sidecar_name(".zip"),
            "training_zip_sha256": _HEX64,
            "base_file": {"type": "string", "minLength": 1, "maxLength": 4096},
            "base_sha256": _HEX64,
            "base_payload_sha256": _HEX64,
            "obs_normalisation_version": {"const": OBS_NORMALISATION_VERSION},
            "action_scale_rad": {"type": "number", "exclusiveMinimum": 0, "maximum": MAX_ACTION_SCALE_RAD},
            "versions": {"type": "object", "maxProperties": 64, "additionalProperties": _TEXT},
            "training": _training_schema(),
            "env_options": env_options,
            "source": {
                "type": "object",
                "additionalProperties": False,
                "properties": {
                    "preset": _TEXT,
                    "robot_seed": {"type": ["integer", "null"]},
                    "noise_seed": {"type": ["integer", "null"]},
                    "seed": {"type": ["integer", "null"]},
                    "backend": _TEXT,
                    "note": _TEXT,
                    # trained with a lab's instrument (its base was calibrated with it)
                    "instrument": {
                        "type": "object",
                        "additionalProperties": False,
                        "required": ["name", "sha256", "setup_seed"],
                        "properties": {
                            "name": _TEXT,
                            "sha256": _HEX64,
                            "setup_seed": {"type": "integer", "minimum": 0},
                        },
                    },
                },
            },
            "budget": {
                "type": "object",
                "additionalProperties": False,
                "properties": {
                    "env_steps": _COUNT,
                    "measurements": _COUNT,
                    "relabelled_transitions": _COUNT,
                    "note": _TEXT,
                },
            },
            "seed": {"type": "integer"},
            # figures of the training study, for the reader; nothing is computed from them
            "evaluation": {
                "type": "object",
                "additionalProperties": False,
                "properties": {
                    "approaches_per_point": {"type": "integer", "minimum": 1},
                    "per_seed": {"type": "array"},
                    "summary": {"type": "object"},
                    "floor": {"type": "object"},
                },
            },
            "converted": {
                "type": "object",
                "additionalProperties": False,
                "properties": {
                    "from_zip_sha256": _HEX64,
                    "from_policy_weights_sha256": _HEX64,
                    "from_json_sha256": _HEX64,
                    "trained_base_sha256": _HEX64,
                    "trained_base_payload_sha256": _HEX64,
                    "trained_versions": {"type": "object", "additionalProperties": _TEXT},
                    "note": _TEXT,
                },
            },
        },
    }


#: JSON Schema (Draft 2020-12) of an ``rl-policy`` payload, checked by ``compensation.read_model_file``
#: before anything is built from it (no SB3 or torch needed to check it).
PAYLOAD_SCHEMA: dict = _payload_schema()
