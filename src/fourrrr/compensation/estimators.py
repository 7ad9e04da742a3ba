"""The compensators as estimators, in scikit-learn's sense: an estimator is constructed with its
hyper-parameters (frozen), ``fit(measurements)`` returns the fitted compensator, built whole, and
the compensator's ``command(targets)`` is its predict. Nothing is set on either afterwards.

    from fourrrr.compensation import Calibration, ResidualMLP
    comp = Calibration("geometric+idw").fit(measurements)       # ours + IDW
    print(comp.identification.report(measurements.targets))
    learned = ResidualMLP(MLPTrainConfig(epochs=500)).fit(measurements)
    alpha = learned.command(targets)                             # (m, n) joint commands [rad]

Both fit through the method registry (:data:`fourrrr.compensation.METHODS`), so what an estimator
returns is what ``fourrrr calibrate``, the main job and the studies fit.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from fourrrr.calibration.identification import GEOMETRIC_IDW_METHOD
from fourrrr.compensation.calibrate import calibrate
from fourrrr.compensation.geometric import GeometricCompensator
from fourrrr.compensation.idw import IDWCompensator
from fourrrr.compensation.registry import LEARNED_METHODS, METHODS, FitContext
from fourrrr.compensation.residual_mlp import LearnedCompensator, MLPTrainConfig
from fourrrr.errors import InputError
from fourrrr.model.geometry import Geometry

if TYPE_CHECKING:
    from fourrrr.measure import Measurements

__all__ = ["Calibration", "ResidualMLP"]


@dataclass(frozen=True)
class Calibration:
    """The model-based calibration (``compensation.calibrate``): ``method`` ``paper``, ``geometric``
    or ``geometric+idw``; ``nominal`` the robot's nominal geometry, which carries the robot (default
    the paper's 4RRR); ``drop_outliers``: leave outlying rows out instead of refusing the campaign."""

    method: str = GEOMETRIC_IDW_METHOD
    nominal: Geometry | None = None
    drop_outliers: bool = False

    def fit(self, measurements: Measurements) -> GeometricCompensator | IDWCompensator:
        """The calibrated compensator of a campaign (targets, commands, measured poses and tracker
        points); its ``identification`` is the fit."""
        m = measurements
        return calibrate(
            m.targets,
            m.alpha_cmd,
            m.measured_poses,
            self.method,
            self.nominal,
            drop_outliers=self.drop_outliers,
            points=(m.m1, m.m2),
        )


@dataclass(frozen=True)
class ResidualMLP:
    """The learned compensator (``residual_mlp``): ``config`` its training (variant, hyper-parameters,
    seed); ``nominal`` the robot's nominal geometry (default the paper's 4RRR). It is fitted as the
    registry's ``mlp-structured`` / ``mlp-pose`` method is: on top of our geometric calibration of
    the same campaign, with ours + IDW as its fallback outside the data."""

    config: MLPTrainConfig = field(default_factory=MLPTrainConfig)
    nominal: Geometry | None = None

    def fit(self, measurements: Measurements) -> LearnedCompensator:
        """The trained compensator of a campaign."""
        if self.config.variant not in LEARNED_METHODS:
            raise InputError(f"variant must be one of {', '.join(LEARNED_METHODS)}, got {self.config.variant!r}")
        robot = None if self.nominal is None else self.nominal.robot
        ctx = FitContext(measurements, {self.config.variant: self.config}, robot=robot)
        method = METHODS[LEARNED_METHODS[self.config.variant]]
        assert method.fit is not None  # a learned method is fitted from a campaign
        comp = method.fit(ctx)
        assert isinstance(comp, LearnedCompensator)  # given its config, a learned method always trains one
        return comp
