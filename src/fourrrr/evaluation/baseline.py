"""Evaluate compensators on a robot: command the targets, move (returning home between poses,
as the campaign does), and compare the attained poses with the targets.

Any n-RRR: the robot's description (``robot.geometry.robot``) sets the held-out points
(``test_points``), the calibration plan and the dense grid (its calibration square); for the
paper's 4RRR they are the paper's.

The simulator knows the true pose; a lab only has the tracker's. Both are kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from fourrrr.compensation import METHODS, Compensator, FitContext, fit_methods
from fourrrr.errors import InputError
from fourrrr.evaluation.metrics import ErrorStats, error_stats, format_table_v
from fourrrr.measure import LaserTracker, Measurements, dense_grid, run_campaign, test_points
from fourrrr.measure import plan as named_plan
from fourrrr.model.description import RobotDescription

BASELINE_PLAN = "paper48"  # the plan of baseline_study unless one is given: the paper's 7 × 7 grid, scaled


@dataclass(frozen=True)
class Evaluation:
    """One compensator on one set of targets.

    true_errors / measured_errors: (n, 3) attained minus target [mm, mm, rad]
    (true_errors is None for a real robot).
    """

    name: str
    targets: npt.NDArray[np.float64]
    measured_errors: npt.NDArray[np.float64]
    true_errors: npt.NDArray[np.float64] | None

    @property
    def errors(self) -> npt.NDArray[np.float64]:
        """The truth where known, else the measurement."""
        return self.true_errors if self.true_errors is not None else self.measured_errors

    @property
    def stats(self) -> ErrorStats:
        return error_stats(self.errors)


EVAL_SEED_OFFSET = 7  # evaluation noise streams are [seed, EVAL_SEED_OFFSET] (robot) and [seed, +1] (tracker)


def evaluate(
    robot,
    compensator: Compensator,
    targets: npt.ArrayLike | None = None,
    *,
    seed: int | None = 0,
    tracker: LaserTracker | None = None,
    name: str | None = None,
    progress: bool = False,
) -> Evaluation:
    """Move ``robot`` to ``compensator.command(targets)`` pose by pose (home between poses) and measure.

    targets: (m, 3) [mm, mm, rad]; default: the robot's held-out points P1..P8 (``test_points``). With ``seed`` the robot's noise stream and the tracker restart from it first, so every
    compensator evaluated with the same seed sees the same noise (a paired comparison); with
    ``seed=None`` the robot goes on as it is and ``tracker`` measures.
    """
    t = np.asarray(test_points(robot.geometry.robot) if targets is None else targets, dtype=np.float64).reshape(-1, 3)
    commands = compensator.command(t)
    if seed is not None:
        robot.reseed([seed, EVAL_SEED_OFFSET])
        tracker = LaserTracker(seed=[seed, EVAL_SEED_OFFSET + 1])
    if tracker is None:
        raise InputError("evaluate: give a tracker when seed is None")
    m = run_campaign(robot, tracker, t, commands=commands, progress=progress)
    true = None if m.true_poses is None else m.true_poses - t
    return Evaluation(name or compensator.kind, t, m.errors, true)


def baseline_compensators(m: Measurements, robot: RobotDescription | None = None) -> dict[str, Compensator]:
    """Every model-based method of the registry (nominal inverse kinematics first) fitted on ``m``,
    a campaign of ``robot`` (None: the campaign's own robot, else the paper's), by method; a
    calibrated one carries its ``identification``."""
    return fit_methods(FitContext(m, robot=robot), model_based_only=True)


def baseline_study(
    robot,
    tracker: LaserTracker,
    plan: npt.ArrayLike | None = None,
    dense_n: int = 25,
    progress: bool = False,
    seed: int = 0,
    approach_from: npt.ArrayLike | None = None,
) -> dict:
    """The model-based baseline end to end on ``robot`` (any n-RRR; its description is
    ``robot.geometry.robot``): campaign on ``plan`` (default: :data:`BASELINE_PLAN` scaled to the
    robot's calibration square), calibrate every method, evaluate on the 8 held-out points
    (``test_points``) and on a dense grid over the calibration square (the paper's: 120 mm).

    ``approach_from``: the poses (m, 3) the plan comes to each target from (``measure.plan_approaches``).

    Returns {"measurements", "compensators", "held_out": {name: Evaluation}, "dense": {...}}.
    """
    desc = robot.geometry.robot
    targets = named_plan(BASELINE_PLAN, robot=desc) if plan is None else plan
    m = run_campaign(robot, tracker, targets, progress=progress, approach_from=approach_from)
    comps = baseline_compensators(m, desc)
    held = {k: evaluate(robot, c, test_points(desc), seed=seed, name=k) for k, c in comps.items()}
    grid = dense_grid(dense_n, desc.workspace.calibration_half_width_mm)
    dense = {k: evaluate(robot, c, grid, seed=seed, name=k) for k, c in comps.items()}
    return {"measurements": m, "compensators": comps, "held_out": held, "dense": dense}


def table(evaluations: dict[str, Evaluation], paper: bool = True) -> str:
    """Table V-style comparison of evaluations (the first is "before"); ``paper``: with the paper's own
    Table V rows beside (its robot's: leave them out for another robot)."""
    stats = {METHODS[k].label if k in METHODS else k: e.stats for k, e in evaluations.items()}
    return format_table_v(stats, paper=paper)
