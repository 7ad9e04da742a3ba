"""Every compensator fourrrr knows, in two tables: what a model file may hold (:data:`KINDS`) and
what a study compares (:data:`METHODS`). Each method key and label is spelled here and nowhere
else; the CLI, ``evaluate``, the story, the study and its report iterate :data:`METHODS`.

Adding a compensator: a module with its class (``command``, and ``save`` when it has a file
kind) and one line in :data:`METHODS` (plus one in :data:`KINDS` for a new file kind).
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fourrrr.calibration.identification import GEOMETRIC_IDW_METHOD, GEOMETRIC_METHOD, PAPER
from fourrrr.compensation.base import Compensator
from fourrrr.compensation.geometric import GEOMETRIC_SCHEMA, GeometricCompensator
from fourrrr.compensation.idw import IDW_SCHEMA, IDWCompensator
from fourrrr.errors import ModelFileError
from fourrrr.io.model_file import read_model_file, register_kinds
from fourrrr.io.shipped import model_or_shipped
from fourrrr.model.geometry import GEOMETRY_VERSION, Geometry

if TYPE_CHECKING:
    from fourrrr.measure.campaign import Measurements

# --- file kinds ---------------------------------------------------------------------------------

RESIDUAL_MLP_KIND = "residual-mlp"
RL_POLICY_KIND = "rl-policy"


def _lazy(module: str, attribute: str) -> Callable[..., Any]:
    """``module.attribute``, imported only when used (the learned kinds import torch / SB3)."""

    def get(*args: Any) -> Any:
        value = getattr(importlib.import_module(module), attribute)
        return value(*args) if args else value

    return get


@dataclass(frozen=True)
class Kind:
    """A compensator kind of the model file: ``load(payload, json_path)`` builds it from a payload
    that ``schema()`` (a JSON Schema) has already accepted."""

    load: Callable[[dict, Path], Any]
    schema: Callable[[], dict]


#: Every kind a model file can have.
KINDS: dict[str, Kind] = {
    GeometricCompensator.kind: Kind(
        lambda payload, path: GeometricCompensator.from_payload(payload), lambda: GEOMETRIC_SCHEMA
    ),
    IDWCompensator.kind: Kind(lambda payload, path: IDWCompensator.from_payload(payload), lambda: IDW_SCHEMA),
    RESIDUAL_MLP_KIND: Kind(
        _lazy("fourrrr.compensation.residual_mlp", "from_payload"),
        _lazy("fourrrr.compensation.residual_mlp", "PAYLOAD_SCHEMA"),
    ),
    RL_POLICY_KIND: Kind(_lazy("fourrrr.rl", "from_payload"), _lazy("fourrrr.rl", "PAYLOAD_SCHEMA")),
}


# the envelope validates each payload against its kind's schema; it sees the table, not the classes
def _schema_of(name: str) -> Callable[[], dict]:
    return lambda: KINDS[name].schema()


register_kinds({name: _schema_of(name) for name in KINDS}, GEOMETRY_VERSION)


def load(path: str | os.PathLike) -> Compensator:
    """Load any saved compensator; refuses corrupt, unknown or mismatched files. A repository default
    ``models/<name>`` that is not there (a wheel installed elsewhere) is the shipped model of that name."""
    path = model_or_shipped(path)
    kind, payload = read_model_file(path)
    try:
        return KINDS[kind].load(payload, Path(path))
    except ModelFileError:
        raise
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(f"{path}: {kind} payload is invalid ({exc})") from None


# --- methods ------------------------------------------------------------------------------------


@dataclass
class FitContext:
    """What a method is fitted from: one calibration campaign and the training configurations of
    the learned methods (``TrainConfig`` by MLP variant; None or absent: not trained). Calibrations
    are computed once per context and shared (the MLPs start from the geometric one)."""

    measurements: Measurements
    training: Mapping[str, Any] = field(default_factory=dict)
    calibrations: dict[str, tuple[Compensator, Any]] = field(default_factory=dict)

    def calibrate(self, method: str) -> tuple[Compensator, Any]:
        """``compensation.calibrate`` of ``method`` on the campaign: (compensator, identification)."""
        if method not in self.calibrations:
            from fourrrr.compensation.calibrate import calibrate

            m = self.measurements
            self.calibrations[method] = calibrate(m.targets, m.alpha_cmd, m.measured_poses, method)
        return self.calibrations[method]


Fit = Callable[[FitContext], "Compensator | None"]


@dataclass(frozen=True)
class Method:
    """A compensation method the study and ``fourrrr evaluate`` compare.

    label: its name in the report, figures and ``fourrrr evaluate``; short_label: in the story's
    22-column Table V (default: label); colour: in the figures; fit: how it is built from a
    campaign (None: not fitted per campaign, e.g. RL, trained apart and read from its file; a fit
    returning None: not asked for this time); model_based: needs no training, so ``evaluate``'s
    baseline has it; calibrated: a ``fourrrr calibrate --method``.
    """

    label: str
    colour: str
    fit: Fit | None = None
    short_label: str | None = None
    model_based: bool = False
    calibrated: bool = False

    @property
    def table_label(self) -> str:
        return self.short_label or self.label


def _nominal(ctx: FitContext) -> Compensator:
    return GeometricCompensator(Geometry.nominal())


def _calibrated(method: str) -> Fit:
    return lambda ctx: ctx.calibrate(method)[0]


def _mlp(variant: str) -> Fit:
    def fit(ctx: FitContext) -> Compensator | None:
        from fourrrr.compensation.residual_mlp import train

        cfg = ctx.training.get(variant)
        if cfg is None:
            return None
        m = ctx.measurements
        return train(ctx.calibrate(GEOMETRIC_METHOD)[1].geometry, m.alpha_cmd, m.measured_poses, cfg).compensator

    return fit


BEFORE = "before"  # the uncalibrated robot: nominal inverse kinematics; reductions are against it
REFERENCE = PAPER  # the paired comparison of the study is against this method
DEFAULT_CALIBRATION = GEOMETRIC_IDW_METHOD  # ``fourrrr calibrate``'s default, and what the MLPs' poses must support
RL_METHOD = "rl"
#: The learned methods by MLP variant (``TrainConfig.variant``).
LEARNED_METHODS = {"structured": "mlp-structured", "pose": "mlp-pose"}

#: Every method, in table order.
METHODS: dict[str, Method] = {
    BEFORE: Method("nominal (before)", "#7f7f7f", _nominal, "before (nominal)", model_based=True),
    REFERENCE: Method(
        "paper: linear + IDW", "#1f77b4", _calibrated(REFERENCE), "paper (lin.+IDW)", model_based=True, calibrated=True
    ),
    GEOMETRIC_METHOD: Method(
        "ours: geometric", "#ff7f0e", _calibrated(GEOMETRIC_METHOD), "ours geometric", model_based=True, calibrated=True
    ),
    DEFAULT_CALIBRATION: Method(
        "ours: geometric + IDW",
        "#2ca02c",
        _calibrated(DEFAULT_CALIBRATION),
        "ours geometric+IDW",
        model_based=True,
        calibrated=True,
    ),
    LEARNED_METHODS["structured"]: Method("ours: MLP structured", "#d62728", _mlp("structured"), "MLP structured"),
    LEARNED_METHODS["pose"]: Method("ours: MLP pose-space", "#9467bd", _mlp("pose"), "MLP pose-space"),
    RL_METHOD: Method("ours: RL policy", "#8c564b"),
}


def fitted_methods() -> tuple[str, ...]:
    """The methods fitted per campaign (the story's and the study's), in table order."""
    return tuple(k for k, m in METHODS.items() if m.fit is not None)


def calibration_methods() -> tuple[str, ...]:
    """The ``fourrrr calibrate --method`` choices."""
    return tuple(k for k, m in METHODS.items() if m.calibrated)


def fit_methods(ctx: FitContext, *, model_based_only: bool = False) -> dict[str, Compensator]:
    """Every method fitted on ``ctx``'s campaign, in table order (those whose fit returns None left out)."""
    out = {}
    for k, m in METHODS.items():
        if m.fit is None or (model_based_only and not m.model_based):
            continue
        comp = m.fit(ctx)
        if comp is not None:
            out[k] = comp
    return out


def labels() -> dict[str, str]:
    return {k: m.label for k, m in METHODS.items()}
