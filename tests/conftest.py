"""Shared fixtures: the paper robot's 48-pose campaign is measured once per session."""

from __future__ import annotations

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")


@pytest.fixture(scope="session")
def paper_campaign():
    """The embedded paper robot (pymunk), measured on the paper's 48-pose plan: (robot, tracker, measurements)."""
    from fourrrr.measure import CALIBRATION_PLAN, LaserTracker, run_campaign
    from fourrrr.robots.presets import make_robot

    robot = make_robot("paper", backend="pymunk", seed=0)
    tracker = LaserTracker(seed=100)
    m = run_campaign(robot, tracker, CALIBRATION_PLAN, progress=False)
    return robot, tracker, m


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
