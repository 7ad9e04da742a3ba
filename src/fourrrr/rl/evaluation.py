"""The held-out test of a policy against its base (:func:`evaluate_approaches`) and the floors no
deterministic compensator can beat (:func:`repeatability_floor`, :func:`target_only_floor`)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from fourrrr.compensation import Compensator
from fourrrr.compensation.framed import FramedCompensator
from fourrrr.errors import InputError
from fourrrr.evaluation.instrument_study import AtTruePlace, errors_in_frame
from fourrrr.measure import LaserTracker, test_points
from fourrrr.measure.setup import InstrumentSetup
from fourrrr.model.description import DEFAULT_ROBOT, RobotDescription
from fourrrr.rl.spaces import HOME_POSE, pose_error, spaces_of
from fourrrr.robots import NO_BACKLASH_PRESET

__all__ = [
    "APPROACHES",
    "EVAL_SEED",
    "FLOOR_REPEATS",
    "approach_sequence",
    "evaluate_approaches",
    "oracle_floor",
    "task_floor",
    "repeatability_floor",
    "rms_stats",
    "run_sequence",
    "target_only_floor",
]

FloatArray = npt.NDArray[np.float64]

APPROACHES = 20  # approaches per held-out point in the evaluation [-]
EVAL_SEED = 1000  # evaluation streams are derived from [EVAL_SEED, seed]
FLOOR_REPEATS = 20  # repeated identical approaches per point for the repeatability floor [-]


def _cell(
    preset: str,
    backend: str,
    seed: int,
    robot: RobotDescription = DEFAULT_ROBOT,
    robot_seed: int | None = None,
    drift_seed: Any = None,
):
    from fourrrr.measure.cell import SimulatedCell
    from fourrrr.robots.presets import make_robot
    from fourrrr.robots.thermal import ThermalDrift

    sim = make_robot(preset, backend=backend, seed=0, robot=robot, robot_seed=robot_seed)
    cell = SimulatedCell(sim, LaserTracker(), drift=None if drift_seed is None else ThermalDrift(drift_seed))
    cell.reset(seed)
    return cell


def approach_sequence(
    approaches: int = APPROACHES,
    seed: int = 0,
    points: FloatArray | None = None,
    half_width_mm: float | None = None,
    robot: RobotDescription = DEFAULT_ROBOT,
) -> tuple[FloatArray, npt.NDArray[np.int64]]:
    """Targets visited in the held-out test: for each point, ``approaches`` times (random previous
    target, the point), interleaved over the points in a seeded random order. ``points`` default to
    the robot's P1..P8 (``measure.test_points(robot)``), ``half_width_mm`` (the previous targets'
    square) to its calibration square.

    Returns (targets (2 n_points approaches, 3), index (n_points approaches,) of the rows that are
    held-out points) and the point number of each such row via ``targets``.
    """
    points = test_points(robot) if points is None else points
    if half_width_mm is None:
        half_width_mm = spaces_of(robot).workspace_half_width_mm
    rng = np.random.default_rng([EVAL_SEED, seed])
    order = rng.permutation(np.repeat(np.arange(len(points)), approaches))
    prev = np.column_stack([rng.uniform(-half_width_mm, half_width_mm, (order.size, 2)), np.zeros(order.size)])
    seq = np.empty((2 * order.size, 3))
    seq[0::2] = prev
    seq[1::2] = points[order]
    return seq, order


def _commands(
    comp: Compensator | None,
    seq: FloatArray,
    robot: RobotDescription = DEFAULT_ROBOT,
    setup: InstrumentSetup | None = None,
) -> FloatArray:
    """Commands (m, n_chains) [rad] of ``comp`` for the base-frame targets (m, 3); None: the robot's
    nominal inverse kinematics. A compensator calibrated with a lab's instrument is given each target
    where the true ``setup`` puts it in that instrument's frame."""
    desc = robot
    if comp is None:
        from fourrrr.model.geometry import Geometry
        from fourrrr.model.kinematics import inverse

        return inverse(Geometry.nominal(desc), seq)
    directed: Any = AtTruePlace(comp, setup) if setup is not None and isinstance(comp, FramedCompensator) else comp
    if getattr(comp, "direction_dependent", False):  # a backlash term: the rows are moved in order
        cmds = directed.command(seq, approach="previous")
    else:
        cmds = directed.command(seq)
    return np.asarray(cmds, dtype=np.float64).reshape(seq.shape[0], desc.n_chains)


def run_sequence(
    cmds: FloatArray | None,
    targets: FloatArray,
    *,
    preset: str = NO_BACKLASH_PRESET,
    backend: str = "pymunk",
    seed: int = 0,
    robot: RobotDescription = DEFAULT_ROBOT,
    robot_seed: int | None = None,
    setup: InstrumentSetup | None = None,
    drift_seed: Any = None,
    feedback: Any = None,
) -> dict[str, FloatArray]:
    """Move a fresh robot cell of ``robot`` (robot ``robot_seed`` of the preset's kind, None its embedded
    one; noise streams from ``seed``) through ``cmds`` (m, n_chains); true and measured errors (m, 3)
    at the base-frame ``targets`` (m, 3), or with ``setup`` those of its instrument's frame
    (``evaluation.instrument_study.errors_in_frame``: the tool point, as a lab scores it).

    ``drift_seed``: the robot drifts (``fourrrr.robots.thermal``, its history from this seed); ``"shift"``
    (m, 3) is then what the expansion did to each move. ``feedback``: a compensator that commands one move
    at a time from the last measured error (``needs_feedback``, its ``command_next``); ``cmds`` is None then.
    """
    from fourrrr.measure import pose_from_points

    cell = _cell(preset, backend, seed, robot, robot_seed, drift_seed)
    true = np.empty_like(targets)
    meas = np.empty_like(targets)
    shift = np.zeros_like(targets)
    weight = np.array([1.0, 1.0, spaces_of(robot).orientation_weight_mm_per_rad])
    last = np.zeros(3)  # the last measured error (δx, δy, r δφ) [mm]
    if feedback is not None and hasattr(feedback, "reset"):
        feedback.reset()  # a compensator with a state of its own (a filter) starts each run afresh
    for i in range(targets.shape[0]):
        if feedback is None:
            assert cmds is not None  # the commands of an open-loop run
            c = cmds[i]
        else:
            previous = targets[i - 1] if i > 0 else HOME_POSE
            c = feedback.command_next(targets[i], previous, last)
        m1, m2 = cell.move(c)
        meas[i] = pose_from_points(np.asarray(m1), np.asarray(m2))
        true[i] = cell.true_pose
        shift[i] = cell.drift_shift
        last = pose_error(meas[i][None], targets[i][None])[0] * weight
    if setup is not None:
        in_frame, read = errors_in_frame(setup, true, targets, [seed, 1])
        return {"true": in_frame, "measured": read, "shift": shift}
    return {"true": pose_error(true, targets), "measured": pose_error(meas, targets), "shift": shift}


def _commanded_run(
    comp: Compensator | None,
    seq: FloatArray,
    seed: int,
    preset: str,
    backend: str,
    robot: RobotDescription,
    robot_seed: int | None,
    setup: InstrumentSetup | None,
    drift_seed: Any = None,
) -> dict[str, FloatArray]:
    """``comp``'s commands for the sequence ``seq`` (m, 3), run on a fresh cell (:func:`run_sequence`);
    one that needs the last reading commands move by move."""
    if getattr(comp, "needs_feedback", False):
        if setup is not None:
            raise InputError("a compensator that reads the last measured error is evaluated in the base frame only")
        return run_sequence(None, seq, preset=preset, backend=backend, seed=seed, robot=robot,
                            robot_seed=robot_seed, drift_seed=drift_seed, feedback=comp)  # fmt: skip
    cmds = _commands(comp, seq, robot, setup)
    return run_sequence(
        cmds, seq, preset=preset, backend=backend, seed=seed, robot=robot, robot_seed=robot_seed, setup=setup,
        drift_seed=drift_seed,
    )  # fmt: skip


def evaluate_approaches(
    compensators: dict[str, Compensator | None],
    *,
    approaches: int = APPROACHES,
    seed: int = 0,
    preset: str = NO_BACKLASH_PRESET,
    backend: str = "pymunk",
    robot: RobotDescription = DEFAULT_ROBOT,
    robot_seed: int | None = None,
    setup: InstrumentSetup | None = None,
    drift: bool = False,
) -> dict[str, dict[str, npt.NDArray[Any]]]:
    """The held-out test (module doc): errors at the held-out rows, ``{name: {"true", "measured", "point"}}``.

    Every compensator gets the same approach sequence and the same robot noise streams
    (``[EVAL_SEED, seed]``); commands are computed open loop for the whole sequence at once
    (an :class:`RLCompensator` sees each row's previous target), or move by move for a compensator
    that reads the last measured error (``needs_feedback``). None = nominal inverse kinematics.
    ``robot``: the robot (its P1..P8, its cell; default the paper's), ``robot_seed`` which one of the
    preset's kind (None: its embedded robot). ``setup``: a lab's instrument in its true setup: the
    compensators calibrated with it are given the targets in its frame, and the errors are its frame's.

    ``drift``: the robot drifts thermally through the sequence (the same history, ``[EVAL_SEED, seed,
    2]``, for every compensator); each entry then has ``"shift"``, what the expansion did to each held-out
    move, the knowledge of :func:`oracle_floor`. With ``drift`` or a compensator that needs the last
    reading, every run starts with a measured move home (the env's reset does it too), not scored.
    """
    seq, order = approach_sequence(approaches, seed, robot=robot)
    home_first = drift or any(getattr(c, "needs_feedback", False) for c in compensators.values())
    if home_first:
        seq = np.vstack([HOME_POSE[None, :], seq])
    first = 1 if home_first else 0
    drift_seed = [EVAL_SEED, seed, 2] if drift else None
    out = {}
    for name, comp in compensators.items():
        r = _commanded_run(comp, seq, EVAL_SEED + seed, preset, backend, robot, robot_seed, setup, drift_seed)
        held = slice(first + 1, None, 2)
        out[name] = {"true": r["true"][held], "measured": r["measured"][held], "point": order}
        if drift:
            out[name]["shift"] = r["shift"][held]
    return out


def task_floor(entry: dict[str, npt.NDArray[Any]]) -> dict[str, float]:
    """The floor of the protocol a compensator's :func:`evaluate_approaches` entry was run on: the
    oracle-tracking floor where the robot drifted (the entry has its ``"shift"``), else the target-only floor."""
    if "shift" in entry:
        return oracle_floor(entry["true"], entry["shift"], entry["point"])
    return target_only_floor(entry["true"], entry["point"])


def oracle_floor(errors: FloatArray, shift: FloatArray, point: npt.NDArray[np.int64]) -> dict[str, float]:
    """The drift task's floor: :func:`target_only_floor` of the errors (n, 3) less what the drift did to
    each move (``shift`` (n, 3)): what a compensator that tracks the drift perfectly (it knows the
    temperature) and knows the target can at best reach."""
    return target_only_floor(np.asarray(errors) - np.asarray(shift), point)


def rms_stats(errors: FloatArray) -> dict[str, float]:
    """RMS position error [µm] and RMS phi error [deg] of errors (n, 3)."""
    pos = np.hypot(errors[:, 0], errors[:, 1])
    return {
        "pos_rms_um": float(np.sqrt(np.mean(pos**2)) * 1e3),
        "phi_rms_deg": float(np.degrees(np.sqrt(np.mean(errors[:, 2] ** 2)))),
        "pos_max_um": float(np.max(pos) * 1e3),
    }


def repeatability_floor(
    base: Compensator | None,
    *,
    repeats: int = FLOOR_REPEATS,
    seed: int = 0,
    preset: str = NO_BACKLASH_PRESET,
    backend: str = "pymunk",
    robot: RobotDescription = DEFAULT_ROBOT,
    robot_seed: int | None = None,
    setup: InstrumentSetup | None = None,
) -> dict[str, float]:
    """The error a perfect deterministic model would still leave on the robot's P1..P8 (``robot_seed``,
    ``setup``: as :func:`evaluate_approaches`).

    Each point is approached ``repeats`` times along the *same* path (the same previous target and
    the same commands); a deterministic compensator can at best remove the mean of those attained
    poses, so the RMS scatter about each point's mean (servo noise + slips; plus tracker noise in
    the measured version) is the floor. Also returned: the scatter about each point's mean over
    *random* approaches, what a model that knows the target but not the approach can at best reach.
    """
    points = test_points(robot)
    hw = spaces_of(robot).workspace_half_width_mm
    rng = np.random.default_rng([EVAL_SEED, seed, 1])
    prev = np.column_stack([rng.uniform(-hw, hw, (len(points), 2)), np.zeros(len(points))])
    order = np.repeat(np.arange(len(points)), repeats)
    seq = np.empty((2 * order.size, 3))
    seq[0::2] = prev[order]
    seq[1::2] = points[order]
    r = _commanded_run(base, seq, EVAL_SEED + seed + 1, preset, backend, robot, robot_seed, setup)
    out = {}
    for key in ("true", "measured"):
        e = r[key][1::2]
        dev = np.concatenate([e[order == i] - e[order == i].mean(axis=0) for i in range(len(points))])
        dev *= math.sqrt(repeats / (repeats - 1))  # unbiased scatter about an estimated mean
        s = rms_stats(dev)
        out[f"{key}_pos_rms_um"], out[f"{key}_phi_rms_deg"] = s["pos_rms_um"], s["phi_rms_deg"]
    return out


def target_only_floor(errors: FloatArray, point: npt.NDArray[np.int64]) -> dict[str, float]:
    """RMS scatter of errors about each held-out point's mean (random approaches): what a model of
    the target alone (no approach direction) can at best reach on this sequence."""
    dev = []
    for i in np.unique(point):
        e = errors[point == i]
        dev.append((e - e.mean(axis=0)) * math.sqrt(len(e) / max(len(e) - 1, 1)))
    s = rms_stats(np.concatenate(dev))
    return {"pos_rms_um": s["pos_rms_um"], "phi_rms_deg": s["phi_rms_deg"]}
