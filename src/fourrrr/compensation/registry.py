"""Every compensator fourrrr knows, in two tables: what a model file may hold (:data:`KINDS`) and
what a study compares (:data:`METHODS`). Each method key and label is spelled where it is
registered and nowhere else; the CLI, ``evaluate``, the story, the study and its report iterate
:data:`METHODS`.

Adding a compensator of this layer: a module with its class (``command``, and ``save`` when it has
a file kind) and one line in :data:`METHODS` (plus one in :data:`KINDS` for a new file kind). A
layer above (the RL policy) or another package adds its own with :func:`register_method` and
:func:`register_kind`, called by a function it names as an entry point of the group
:data:`PLUGIN_GROUP` in its package metadata::

    [project.entry-points."fourrrr.plugins"]
    my-compensator = "my_package.fourrrr_plugin:register"

The plug-ins are loaded the first time a table is read, so nothing here imports them.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator, Mapping, MutableMapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fourrrr.calibration.identification import GEOMETRIC_IDW_METHOD, GEOMETRIC_METHOD, PAPER
from fourrrr.compensation.base import Compensator
from fourrrr.compensation.geometric import GEOMETRIC_SCHEMA, GeometricCompensator
from fourrrr.compensation.idw import IDW_SCHEMA, IDWCompensator
from fourrrr.errors import InputError
from fourrrr.io.distribution import entry_points
from fourrrr.model.description import DEFAULT_ROBOT, RobotDescription
from fourrrr.model.geometry import Geometry

if TYPE_CHECKING:
    from fourrrr.measure.campaign import Measurements

# --- file kinds ---------------------------------------------------------------------------------

RESIDUAL_MLP_KIND = "residual-mlp"
#: The entry-point group whose functions register plug-in kinds and methods (module doc).
PLUGIN_GROUP = "fourrrr.plugins"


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


_plugins_loaded = False


def load_plugins() -> None:
    """Call every entry point of :data:`PLUGIN_GROUP` once (each registers its kinds and methods).
    A plug-in that fails to load is one line naming it."""
    global _plugins_loaded
    if _plugins_loaded:
        return
    _plugins_loaded = True  # first: a plug-in reads the tables while it registers
    for ep in entry_points(PLUGIN_GROUP):
        try:
            ep.load()()
        except Exception as exc:  # noqa: BLE001 - a third party's error, reported with its name
            raise InputError(f"fourrrr plug-in {ep.name!r} ({ep.value}) failed to register: {exc}") from exc


class Registry(MutableMapping[str, Any]):
    """A table of this module: the entries defined here, then those the plug-ins register (loaded on
    the first read, :func:`load_plugins`), in that order."""

    def __init__(self, what: str, entries: Mapping[str, Any]) -> None:
        self._what = what
        self._entries = dict(entries)

    def __getitem__(self, key: str) -> Any:
        load_plugins()
        return self._entries[key]

    def __iter__(self) -> Iterator[str]:
        load_plugins()
        return iter(self._entries)

    def __len__(self) -> int:
        load_plugins()
        return len(self._entries)

    def __setitem__(self, key: str, value: Any) -> None:
        self._entries[key] = value

    def __delitem__(self, key: str) -> None:
        del self._entries[key]

    def add(self, key: str, value: Any) -> None:
        """Register ``value`` as ``key``; a key already taken is refused (one line)."""
        if not isinstance(key, str) or not key or key != key.strip():
            raise InputError(f"a {self._what} needs a non-empty name without surrounding spaces, got {key!r}")
        if key in self._entries:
            raise InputError(f"{self._what} {key!r} is already registered")
        self._entries[key] = value


#: Every kind a model file can have.
KINDS: Registry = Registry(
    "compensator kind",
    {
        GeometricCompensator.kind: Kind(
            lambda payload, path: GeometricCompensator.from_payload(payload), lambda: GEOMETRIC_SCHEMA
        ),
        IDWCompensator.kind: Kind(lambda payload, path: IDWCompensator.from_payload(payload), lambda: IDW_SCHEMA),
        RESIDUAL_MLP_KIND: Kind(
            _lazy("fourrrr.compensation.residual_mlp", "from_payload"),
            _lazy("fourrrr.compensation.residual_mlp", "PAYLOAD_SCHEMA"),
        ),
    },
)


def register_kind(name: str, kind: Kind) -> None:
    """Let model files hold compensators of kind ``name`` (``kind.load`` builds one from a payload
    ``kind.schema()`` accepted)."""
    KINDS.add(name, kind)


# --- methods ------------------------------------------------------------------------------------


@dataclass
class FitContext:
    """What a method is fitted from: one calibration campaign of ``robot`` (a description; None: the
    campaign's own ``robot`` if it has one, else the paper's) and the training configurations of
    the learned methods (``MLPTrainConfig`` by MLP variant; None or absent: not trained). Calibrations
    are computed once per context and shared (the MLPs start from the geometric one)."""

    measurements: Measurements
    training: Mapping[str, Any] = field(default_factory=dict)
    calibrations: dict[str, GeometricCompensator | IDWCompensator] = field(default_factory=dict)
    robot: RobotDescription | None = None

    @property
    def description(self) -> RobotDescription:
        """The robot the campaign was measured on."""
        robot = self.robot if self.robot is not None else getattr(self.measurements, "robot", None)
        desc = robot if isinstance(robot, RobotDescription) else DEFAULT_ROBOT
        width = self.measurements.alpha_cmd.shape[-1]
        if width != desc.n_chains:
            raise InputError(
                f"the campaign has {width} joint angles per pose, robot {desc.name!r} has {desc.n_chains} chains; "
                f"fit it with the robot it was measured on (FitContext robot=)"
            )
        return desc

    def calibrate(self, method: str) -> GeometricCompensator | IDWCompensator:
        """``compensation.calibrate`` of ``method`` on the campaign (its ``identification`` inside)."""
        if method not in self.calibrations:
            from fourrrr.compensation.calibrate import calibrate

            m = self.measurements
            nominal = Geometry.nominal(self.description)
            sigma = getattr(m, "sigma", None)
            self.calibrations[method] = calibrate(
                m.targets, m.alpha_cmd, m.measured_poses, method, nominal, sigma=sigma
            )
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
    return GeometricCompensator(Geometry.nominal(ctx.description))


def _calibrated(method: str) -> Fit:
    return lambda ctx: ctx.calibrate(method)


def _mlp(variant: str) -> Fit:
    def fit(ctx: FitContext) -> Compensator | None:
        from fourrrr.compensation.residual_mlp import train

        cfg = ctx.training.get(variant)
        if cfg is None:
            return None
        m = ctx.measurements
        rep = m.repeatability() if hasattr(m, "repeatability") else None
        return train(
            ctx.calibrate(GEOMETRIC_METHOD).geometry,
            m.alpha_cmd,
            m.measured_poses,
            cfg,
            targets=m.targets,
            fallback=ctx.calibrate(DEFAULT_CALIBRATION),
            repeatability=None if rep is None else rep.sigma_mm_mm_rad,
            sigma=getattr(m, "sigma", None),
            approach_cmd=getattr(m, "approach_cmd", None),
        ).compensator

    return fit


BEFORE = "before"  # the uncalibrated robot: nominal inverse kinematics; reductions are against it
REFERENCE = PAPER  # the paired comparison of the study is against this method
DEFAULT_CALIBRATION = GEOMETRIC_IDW_METHOD  # ``fourrrr calibrate``'s default, and what the MLPs' poses must support
#: The learned methods by MLP variant (``MLPTrainConfig.variant``).
LEARNED_METHODS = {"structured": "mlp-structured", "pose": "mlp-pose"}

#: Every method, in table order (plug-ins' after these).
METHODS: Registry = Registry(
    "compensation method",
    {
        BEFORE: Method("nominal (before)", "#7f7f7f", _nominal, "before (nominal)", model_based=True),
        REFERENCE: Method(
            "paper: linear + IDW",
            "#1f77b4",
            _calibrated(REFERENCE),
            "paper (lin.+IDW)",
            model_based=True,
            calibrated=True,
        ),
        GEOMETRIC_METHOD: Method(
            "ours: geometric",
            "#ff7f0e",
            _calibrated(GEOMETRIC_METHOD),
            "ours geometric",
            model_based=True,
            calibrated=True,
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
    },
)


def register_method(key: str, method: Method) -> None:
    """Add ``method`` to what the study and ``fourrrr evaluate`` compare (and, with
    ``method.calibrated``, to ``fourrrr calibrate --method``), after the methods already there."""
    METHODS.add(key, method)


def fitted_methods() -> tuple[str, ...]:
    """The methods fitted per campaign (the story's and the study's), in table order."""
    return tuple(k for k, m in METHODS.items() if m.fit is not None)


def calibration_methods() -> tuple[str, ...]:
    """The ``fourrrr calibrate --method`` choices."""
    return tuple(k for k, m in METHODS.items() if m.calibrated)


def calibration_method_help(quote: str = "") -> str:
    """``paper (paper: linear + IDW); geometric (ours: geometric); ...``: each choice and its label."""
    return "; ".join(f"{quote}{k}{quote} ({METHODS[k].label})" for k in calibration_methods())


def fit_methods(
    ctx: FitContext, *, model_based_only: bool = False, failed: dict[str, str] | None = None
) -> dict[str, Compensator]:
    """Every method fitted on ``ctx``'s campaign, in table order (those whose fit returns None left out).

    With ``failed`` (a dict to fill), a method other than :data:`DEFAULT_CALIBRATION` (which the
    learned methods build on) whose fit raises a ``CalibrationError`` is left out and its one-line
    reason recorded there (the paper's one-step solve on a 6RRR gives no robot that assembles);
    without it, the error is raised."""
    from fourrrr.calibration import CalibrationError

    out = {}
    for k, m in METHODS.items():
        if m.fit is None or (model_based_only and not m.model_based):
            continue
        try:
            comp = m.fit(ctx)
        except CalibrationError as exc:
            if failed is None or k == DEFAULT_CALIBRATION:
                raise
            failed[k] = str(exc)
            continue
        if comp is not None:
            out[k] = comp
    return out


def labels() -> dict[str, str]:
    return {k: m.label for k, m in METHODS.items()}
