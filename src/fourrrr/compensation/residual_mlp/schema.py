"""The residual-mlp model file: the JSON Schema of its payload and the bounds a file may ask for.

Files: ``<stem>.json`` (an ``io.model_file`` document: geometry, features, normalisation,
architecture, training-data hash, versions, the weights file name and its SHA-256; validated against
:data:`PAYLOAD_SCHEMA` before use) and ``<stem>-<sha16>.pt`` (a ``torch.save`` of the state dict,
content-addressed, loaded with ``weights_only=True``).
"""

from __future__ import annotations

from fourrrr.calibration.identification import GEOMETRIC_IDW_METHOD, GEOMETRIC_METHOD
from fourrrr.compensation.geometric import GEOMETRIC_SCHEMA
from fourrrr.compensation.idw import IDW_SCHEMA
from fourrrr.compensation.registry import RESIDUAL_MLP_KIND
from fourrrr.model.description import MAX_CHAINS, MIN_CHAINS
from fourrrr.model.geometry import GEOMETRY_SCHEMA, GEOMETRY_VERSION
from fourrrr.model.joint_basis import DIRECTION_KEY

KIND = RESIDUAL_MLP_KIND
VARIANTS = ("structured", "pose")
WEIGHTS_FORMAT = 1
MAX_MEMBERS = 64  # ensemble members a model file may ask for [-]
MAX_HIDDEN = 1024  # hidden units per network a model file may ask for [-]
MAX_HARMONICS = 64  # Fourier harmonics per chain a model file may ask for [-]
MAX_SUPPORT_POINTS = 100_000  # training targets a model file's domain may list [-]


def _numbers(lo: int | None = None, hi: int | None = None) -> dict:
    """A list of ``lo`` (to ``hi``) numbers."""
    sizes = {} if lo is None else {"minItems": lo, "maxItems": lo if hi is None else hi}
    return {"type": "array", "items": {"type": "number"}, **sizes}


#: JSON Schema of a residual-mlp payload: every field a loader reads, with its type and bounds.
PAYLOAD_SCHEMA: dict = {
    "type": "object",
    "required": [
        "variant",
        "weights_file",
        "weights_sha256",
        "weights_format",
        "geometry",
        "geometry_version",
        "mode",
        "domain",
        "features",
        "normalisation",
        "architecture",
    ],
    "properties": {
        "variant": {"enum": list(VARIANTS)},
        "weights_file": {"type": "string", "minLength": 1, "maxLength": 255},
        "weights_sha256": {"type": "string", "pattern": "^[0-9a-f]{64}$"},
        "weights_format": {"const": WEIGHTS_FORMAT},
        "geometry": GEOMETRY_SCHEMA,
        "geometry_version": {"enum": [GEOMETRY_VERSION, 1]},  # 1: a file of the paper's robot, before robot files
        "mode": {"enum": [1, -1]},
        "domain": {
            "oneOf": [
                {"type": "null"},
                {
                    "type": "object",
                    "required": ["lo_mm_mm_rad", "hi_mm_mm_rad", "ramp_mm", "fallback_geometry"],
                    "properties": {
                        "lo_mm_mm_rad": _numbers(3),
                        "hi_mm_mm_rad": _numbers(3),
                        "ramp_mm": {"type": "number", "exclusiveMinimum": 0, "maximum": 1e3},
                        "fallback_geometry": GEOMETRY_SCHEMA,
                        "rule": {"type": "string"},
                    },
                    "additionalProperties": False,
                },
                {
                    "type": "object",
                    "required": [
                        "kind",
                        "points_mm_mm_rad",
                        "radius_mm",
                        "ramp_mm",
                        "learned",
                        "fallback",
                        "fallback_sigma_mm_mm_rad",
                    ],
                    "properties": {
                        "kind": {"const": "support"},
                        "points_mm_mm_rad": {
                            "type": "array",
                            "minItems": 1,
                            "maxItems": MAX_SUPPORT_POINTS,
                            "items": _numbers(3),
                        },
                        "radius_mm": {"type": "number", "exclusiveMinimum": 0, "maximum": 1e3},
                        "ramp_mm": {"type": "number", "exclusiveMinimum": 0, "maximum": 1e3},
                        "learned": {"type": "boolean"},
                        "fallback": {
                            "oneOf": [
                                {
                                    "type": "object",
                                    "required": ["kind", "payload"],
                                    "properties": {"kind": {"const": kind}, "payload": schema},
                                    "additionalProperties": False,
                                }
                                for kind, schema in (
                                    (GEOMETRIC_METHOD, GEOMETRIC_SCHEMA),
                                    (GEOMETRIC_IDW_METHOD, IDW_SCHEMA),
                                )
                            ]
                        },
                        "fallback_sigma_mm_mm_rad": _numbers(3),
                        "rule": {"type": "string"},
                    },
                    "additionalProperties": False,
                },
            ]
        },
        "uncertainty_model": {
            "type": "object",
            "properties": {
                "residual_sigma_mm_mm_rad": {"oneOf": [{"type": "null"}, _numbers(3)]},
                "joint_sigma_rad": {"oneOf": [{"type": "null"}, {"type": "number", "minimum": 0}]},
                "covariance": {"type": ["string", "null"]},
            },
        },
        "features": {
            "type": "object",
            "required": ["kind"],
            "properties": {
                "kind": {"enum": ["fourier-half-range", "fourier-periodic", "pose"]},
                "harmonics": {"type": "integer", "minimum": 1, "maximum": MAX_HARMONICS},
                "period_rad": {"type": "number", "exclusiveMinimum": 0},
                "lo_rad": _numbers(MIN_CHAINS, MAX_CHAINS),  # one per chain (the loader checks the count)
                "hi_rad": _numbers(MIN_CHAINS, MAX_CHAINS),
                "input": {"type": "string"},
                DIRECTION_KEY: {"type": "string"},  # the backlash column (the loader checks its text)
            },
        },
        "normalisation": {"type": "object"},
        "architecture": {
            "type": "object",
            "required": ["members", "hidden", "shapes"],
            "properties": {
                "members": {"type": "integer", "minimum": 1, "maximum": MAX_MEMBERS},
                "hidden": {"type": "integer", "minimum": 1, "maximum": MAX_HIDDEN},
                "shapes": {
                    "type": "object",
                    "additionalProperties": {
                        "type": "array",
                        "maxItems": 4,
                        "items": {"type": "integer", "minimum": 1, "maximum": 4096},
                    },
                },
            },
        },
        "versions": {"type": "object"},
        "training": {"type": "object"},
        "training_data_sha256": {"type": "string"},
        "uncertainty": {"type": "object"},
        "source": {"type": "object"},
    },
}
