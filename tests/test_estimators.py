"""The compensators as estimators (``compensation.estimators``): constructed with hyper-parameters,
``fit(measurements)`` returns the fitted compensator, built whole; what it returns is what the
method registry fits (the CLI, the main job and the studies fit through it)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fourrrr.compensation import METHODS, Calibration, FitContext, GeometricCompensator, IDWCompensator
from fourrrr.measure import CALIBRATION_PLAN, TEST_POINTS, LaserTracker, run_campaign
from fourrrr.model import forward
from fourrrr.model.description import shipped_robot
from fourrrr.model.geometry import Geometry
from fourrrr.robots.presets import make_robot


@pytest.fixture(scope="module")
def campaign():
    """The paper preset (its planted 28 errors, non-geometric errors off) on the analytic backend."""
    robot = make_robot("paper", backend="analytic", nongeometric=False)
    return robot, run_campaign(robot, LaserTracker(seed=1), CALIBRATION_PLAN, progress=False)


def test_calibration_recovers_the_planted_geometry_and_carries_its_fit(campaign):
    robot, m = campaign
    est = Calibration("geometric")
    comp = est.fit(m)
    assert isinstance(comp, GeometricCompensator) and comp.identification is not None
    assert comp.identification.geometry == comp.geometry and comp.identification.method == "ours"
    # compensated on the true robot, P1..P8 land within a few µm (tracker noise 1-2 µm, SPEC §6)
    err = forward(robot.geometry, comp.command(TEST_POINTS)) - TEST_POINTS
    assert np.max(np.hypot(err[:, 0], err[:, 1])) < 5e-3  # [mm]
    with pytest.raises(dataclasses.FrozenInstanceError):
        est.method = "paper"  # type: ignore[misc]


@pytest.mark.parametrize("method", ["paper", "geometric", "geometric+idw"])
def test_an_estimator_fits_what_the_registry_fits(campaign, method):
    _, m = campaign
    comp = Calibration(method).fit(m)
    want = METHODS[method].fit(FitContext(m))  # type: ignore[misc]
    assert type(comp) is type(want)
    np.testing.assert_array_equal(comp.command(TEST_POINTS), want.command(TEST_POINTS))
    if method != "geometric":
        assert isinstance(comp, IDWCompensator) and comp.identification is comp.base.identification


def test_the_robot_comes_with_the_nominal_geometry():
    three = shipped_robot("3rrr-120")
    robot = make_robot("paper", backend="analytic", nongeometric=False, robot=three)
    m = run_campaign(robot, LaserTracker(seed=1), CALIBRATION_PLAN, progress=False)
    comp = Calibration("geometric", Geometry.nominal(three)).fit(m)
    assert comp.robot == three and comp.command(TEST_POINTS).shape == (8, 3)


def test_the_residual_mlp_is_the_registrys_learned_method_built_whole():
    pytest.importorskip("torch")
    from fourrrr.compensation import LearnedCompensator, MLPTrainConfig, ResidualMLP
    from fourrrr.compensation.registry import LEARNED_METHODS

    robot = make_robot("paper", backend="analytic")  # with its reducer (transmission) errors
    m = run_campaign(robot, LaserTracker(seed=1), CALIBRATION_PLAN, progress=False)
    cfg = MLPTrainConfig(epochs=40, ensemble=2, hidden=4, harmonics=4, select=False)
    comp = ResidualMLP(cfg).fit(m)
    want = METHODS[LEARNED_METHODS["structured"]].fit(FitContext(m, {"structured": cfg}))  # type: ignore[misc]
    assert isinstance(comp, LearnedCompensator) and comp.domain is not None  # its support, at construction
    assert comp.command(TEST_POINTS).tobytes() == want.command(TEST_POINTS).tobytes()
    with pytest.raises(ValueError, match="variant must be one of structured, pose"):
        ResidualMLP(dataclasses.replace(cfg, variant="lstm")).fit(m)
