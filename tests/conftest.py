"""Shared fixtures: the paper robot's 48-pose campaign is measured once per session."""

from __future__ import annotations

import os

# One thread per test process, set before numpy or torch load: pytest-xdist runs a process per core,
# and a second BLAS / OpenMP / torch thread per process only spins against the other worker (measured:
# 700 SAC steps took 11.1 s of CPU on one thread, 16.0 s on two, in the same wall time). Subprocesses
# inherit it; the library's training pins its own threads anyway.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
# One process per study's local pool, for the same reason: a pool of two spawned workers on top of two
# test processes cost 10 s of CPU in imports per quick study against 5 for one (measured: 32.7 s of CPU
# with two workers, 27.4 with one, 22.6 in-process). A test of the pool itself names its workers.
os.environ.setdefault("FOURRRR_WORKERS", "1")

import matplotlib  # noqa: E402 - after the thread settings
import numpy as np  # noqa: E402
import pytest  # noqa: E402

matplotlib.use("Agg")


# The files whose tests take longest (a few minutes of CPU each, most of them one xdist_group that runs
# on one worker), collected first: pytest-xdist hands work out in collection order, so a long group
# started last kept one core busy while the other sat idle (the suite's wall was ~30 % above its CPU
# time / 2). Only the order changes; every test still runs.
LONGEST_FIRST = (
    "test_report.py",
    "test_study_engines.py",
    "test_pipeline.py",
    "test_rl_jobs.py",
    "test_rl_parts.py",
    "test_study_cache.py",
    "test_silent_failures.py",
    "test_train_residual.py",
    "test_report_instrument.py",
    "test_measurement.py",
)


def pytest_collection_modifyitems(items):
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(LONGEST_FIRST)))  # stable: the rest keep their order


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
