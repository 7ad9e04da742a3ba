"""The model-based baseline with a lab's instrument (SPEC §12): a simulated robot measured by an
instrument in its setup (metres away at any angle, its points mm off their mounts), every method
calibrated through the registration, and each scored where the lab would score it: the true tool
point (the instrument's point 1) and the platform's orientation, in the instrument's frame, at
targets given there (the held-out points P1..P8 and the dense grid, as the true setup puts them).

``fourrrr evaluate --instrument FILE`` runs it; ``benchmarks/instrument_frames.py`` compares it with
the same robot measured by the paper's tracker in the base frame.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from fourrrr.compensation import FitContext, fit_methods
from fourrrr.compensation.calibrate import framed, registered_measurements
from fourrrr.evaluation.baseline import BASELINE_PLAN, EVAL_SEED_OFFSET, Evaluation
from fourrrr.measure import LaserTracker, dense_grid, run_campaign, test_points
from fourrrr.measure import plan as named_plan
from fourrrr.measure.readings import run_instrument_campaign
from fourrrr.measure.setup import InstrumentSetup, SimulatedInstrument
from fourrrr.model.geometry import Geometry
from fourrrr.model.kinematics import wrap_angle


class AtTruePlace:
    """A framed compensator asked, for a base-frame pose, for that pose's place in its instrument's frame
    as the true ``setup`` puts it (how a lab gives the target): a simulator's studies and envs keep base
    poses as their targets. ``sigma_methods``: the predictive-σ methods to forward the same way (each
    only where the inner compensator has it); every other attribute is the framed compensator's."""

    def __init__(self, comp: Any, setup: InstrumentSetup, sigma_methods: tuple[str, ...] = ()) -> None:
        self.comp, self.setup, self.sigma_methods = comp, setup, sigma_methods

    def __getattr__(self, name: str) -> Any:
        if name in ("comp", "setup", "sigma_methods"):
            raise AttributeError(name)
        if name in self.sigma_methods:
            if not callable(getattr(getattr(self.comp, "inner", self.comp), name, None)):
                raise AttributeError(name)
            return lambda targets: getattr(self.comp, name)(self.setup.tool_points(np.atleast_2d(targets)))
        return getattr(self.comp, name)

    def command(self, target_poses: npt.ArrayLike, approach: Any = "home") -> npt.NDArray[np.float64]:
        """The framed compensator's commands for base-frame poses (m, 3), each at its place in the instrument's
        frame; ``approach`` goes to a direction-dependent model (joint space, the same in any frame)."""
        t = self.setup.tool_points(np.atleast_2d(target_poses))
        if getattr(self.comp, "direction_dependent", False):
            return self.comp.command(t, approach=approach)
        return self.comp.command(t)


def evaluate_in_frame(
    robot, compensator, setup: InstrumentSetup, base_targets: npt.ArrayLike, seed: int = 0
) -> Evaluation:
    """Command ``compensator`` (a framed one: targets in the instrument's frame) at the targets the true
    ``setup`` puts at the base-frame poses ``base_targets`` (m, 3), move (home between), and compare the
    true tool pose in the instrument's frame with the target: an :class:`Evaluation` whose errors are
    (δx, δy of the tool point [mm], δφ [rad]) in that frame (``measured_errors``: as the instrument reads
    them, its noise in)."""
    targets = setup.tool_points(base_targets)
    commands = compensator.command(targets)
    robot.reseed([seed, EVAL_SEED_OFFSET])
    m = run_campaign(robot, LaserTracker.ideal(), targets, commands=commands, progress=False)
    assert m.true_poses is not None
    true, measured = errors_in_frame(setup, m.true_poses, base_targets, [seed, EVAL_SEED_OFFSET + 1])
    return Evaluation(compensator.kind, targets, measured, true)


def errors_in_frame(
    setup: InstrumentSetup, true_poses: npt.ArrayLike, base_targets: npt.ArrayLike, seed: Any
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """The errors (m, 3) a lab scores in its instrument's frame, true and as read (the instrument's noise
    from ``seed``), of the attained base-frame poses ``true_poses`` (m, 3) at the targets the true
    ``setup`` puts at ``base_targets`` (m, 3): δx, δy of the tool point (its point 1) [mm] and δφ [rad]
    (the read one keeps the true δφ: a one-point instrument reads none)."""
    targets = setup.tool_points(base_targets)
    read = SimulatedInstrument(setup, seed=seed).measure_points(true_poses)
    true = setup.tool_points(true_poses) - targets
    measured = np.column_stack([read[:, 0] - targets[:, :2], true[:, 2]])
    for e in (true, measured):
        e[:, 2] = wrap_angle(e[:, 2])
    return true, measured


def instrument_study(
    robot,
    setup: InstrumentSetup,
    plan: npt.ArrayLike | None = None,
    dense_n: int = 25,
    seed: int = 0,
    approach_from: npt.ArrayLike | None = None,
) -> dict:
    """The baseline of :func:`fourrrr.evaluation.baseline.baseline_study` with ``setup``'s instrument:
    the plan (default :data:`BASELINE_PLAN`) read by it, the frame and mounts registered, every
    model-based method fitted on the registered poses and framed, each evaluated in the instrument's
    frame (:func:`evaluate_in_frame`) on P1..P8 and the dense grid. Returns {"readings", "registration",
    "compensators", "held_out", "dense"}."""
    desc = robot.geometry.robot
    targets = named_plan(BASELINE_PLAN, robot=desc) if plan is None else plan
    readings = run_instrument_campaign(
        robot, SimulatedInstrument(setup, seed=[seed, 1]), targets, progress=False, approach_from=approach_from
    )
    m, reg = registered_measurements(readings, Geometry.nominal(desc))
    comps = {
        k: framed(c, setup.instrument, reg)
        for k, c in fit_methods(FitContext(m, robot=desc), model_based_only=True).items()
    }
    grid = dense_grid(dense_n, desc.workspace.calibration_half_width_mm)
    held = {k: evaluate_in_frame(robot, c, setup, test_points(desc), seed) for k, c in comps.items()}
    dense = {k: evaluate_in_frame(robot, c, setup, grid, seed) for k, c in comps.items()}
    return {"readings": readings, "registration": reg, "compensators": comps, "held_out": held, "dense": dense}


class SimulatedLab:
    """A simulated robot read by a lab's instrument in its true ``setup`` (the truth a lab does not know):
    what the studies do with it, each step as ``fourrrr measure / calibrate / evaluate --instrument`` do.
    :meth:`campaign` measures and registers, :meth:`framed` gives a base-frame compensator the targets
    where the setup puts them, :meth:`evaluate` scores in the instrument's frame."""

    def __init__(self, setup: InstrumentSetup) -> None:
        self.setup = setup

    @property
    def instrument(self):
        return self.setup.instrument

    def campaign(
        self,
        robot,
        targets: npt.ArrayLike,
        seed: Any,
        progress: bool = False,
        approach_from: npt.ArrayLike | None = None,
    ):
        """The plan ``targets`` (m, 3) read by the instrument (its noise from ``seed``; each target from
        ``approach_from``'s row, default home), registered: (measurements of the registered poses, the
        registration)."""
        inst = SimulatedInstrument(self.setup, seed=seed)
        readings = run_instrument_campaign(robot, inst, targets, progress=progress, approach_from=approach_from)
        return registered_measurements(readings, Geometry.nominal(robot.geometry.robot))

    def framed(self, comp: Any, registration: Any, sigma_methods: tuple[str, ...] = ()) -> AtTruePlace:
        """``comp`` (fitted on the registered poses) as a lab runs it: framed by the registration, given
        each base-frame target at its place in the instrument's frame as the true setup puts it
        (``sigma_methods``: as :class:`AtTruePlace`'s)."""
        return AtTruePlace(framed(comp, self.instrument, registration), self.setup, sigma_methods)

    def evaluate(self, robot, comp: Any, points: npt.ArrayLike | None, seed: int) -> dict[str, npt.NDArray[np.float64]]:
        """``comp`` (a :meth:`framed` one) at the base-frame ``points`` (m, 3) (None: the robot's P1..P8),
        home between: the true and read errors (m, 3) of the tool point in the instrument's frame
        (:func:`evaluate_in_frame`)."""
        inner = comp.comp if isinstance(comp, AtTruePlace) else comp
        pts = test_points(robot.geometry.robot) if points is None else np.asarray(points, dtype=np.float64)
        ev = evaluate_in_frame(robot, inner, self.setup, pts, seed)
        assert ev.true_errors is not None
        return {"true": ev.true_errors, "measured": ev.measured_errors}


def simulated_lab(instrument: Any, setup_seed: int, robot_seed: int | None = None) -> SimulatedLab | None:
    """The lab of ``instrument`` (None or the paper's tracker: None, today's base-frame path) in the setup
    ``measure.setup.simulated_setup`` draws: from ``setup_seed`` for the preset's embedded robot (as
    ``fourrrr measure --setup-seed`` and the env's ``instrument_setup_seed``), from ``[setup_seed,
    robot_seed]`` for robot ``robot_seed`` (as the accuracy study)."""
    from fourrrr.measure.instrument import DEFAULT_INSTRUMENT
    from fourrrr.measure.setup import simulated_setup

    if instrument is None or instrument == DEFAULT_INSTRUMENT:
        return None
    seed: Any = setup_seed if robot_seed is None else [setup_seed, robot_seed]
    return SimulatedLab(simulated_setup(instrument, seed))
