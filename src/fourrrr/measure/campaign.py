"""Measurement campaigns: a robot moved to target poses and measured by the tracker (SPEC §6).

Units: every name at a boundary carries its unit (``x_mm``, ``phi_deg``); inside, lengths
are mm and angles rad. Poses are arrays of shape (n, 3) [mm, mm, rad].
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from tqdm import tqdm

from fourrrr.console import bar_disabled
from fourrrr.errors import InputError
from fourrrr.measure.repeats import IntArray, Repeatability, repeat_groups, repeatability
from fourrrr.measure.tracker import LaserTracker, pose_from_points
from fourrrr.model.description import MIN_CHAINS
from fourrrr.model.geometry import Geometry
from fourrrr.model.joint_basis import approach_direction
from fourrrr.model.kinematics import alpha_columns, as_batch, home_command, inverse, wrap_angle

FloatArray = npt.NDArray[np.float64]


def freeze_fields(obj: object, fields: dict[str, FloatArray], true_poses: npt.ArrayLike | None, n: int) -> None:
    """Set a frozen campaign's checked arrays, and its ``true_poses`` (n, 3) when given, as read-only copies."""
    if true_poses is not None:
        fields["true_poses"] = batch_rows(true_poses, 3, "true_poses", n)
    for name, a in fields.items():
        a = np.array(a, dtype=np.float64, copy=True)
        a.setflags(write=False)
        object.__setattr__(obj, name, a)


def batch_rows(
    values: npt.ArrayLike, width: int, name: str, rows: int, of: str = "targets", columns: tuple[str, ...] | None = None
) -> FloatArray:
    """``values`` as (rows, width) finite numbers (``as_batch``), one row per row of ``of``; InputError
    naming ``name`` otherwise."""
    a, _ = as_batch(values, width, name, columns=columns)
    if a.shape[0] != rows:
        raise InputError(f"{name}: {a.shape[0]} rows, {of} has {rows}")
    return a


def checked_approach(approach_cmd: npt.ArrayLike, n_chains: int, rows: int, of: str = "targets") -> FloatArray:
    """A campaign's ``approach_cmd``: (rows, n_chains) finite commands [rad], one per row of ``of``."""
    return batch_rows(approach_cmd, n_chains, "approach_cmd", rows, of, columns=alpha_columns(max(n_chains, 1)))


def campaign_directions(alpha_cmd: FloatArray, approach_cmd: npt.ArrayLike | None, home: FloatArray) -> FloatArray:
    """Each joint's approach direction (m, n) to a campaign's commands alpha_cmd (m, n) [rad]: from its
    ``approach_cmd`` (m, n) [rad], or (None) from ``home`` (n,) [rad], as a campaign that returns home
    before every pose moves (``model.joint_basis.approach_direction``)."""
    if approach_cmd is None:
        return approach_direction(alpha_cmd, np.asarray(home, dtype=np.float64)[None, :])
    start = checked_approach(approach_cmd, alpha_cmd.shape[1], alpha_cmd.shape[0], of="alpha_cmd")
    return approach_direction(alpha_cmd, start)


@dataclass(frozen=True)
class Measurements:
    """One measurement campaign (or a lab's CSV).

    targets: (m, 3) [mm, mm, rad], target poses. alpha_cmd: (m, n) [rad], the encoder
    angles commanded there, one per chain of the robot (n >= 3). m1, m2: (m, 2) [mm], measured
    O1' and O2'. true_poses: (m, 3) [mm, mm, rad], where the simulated robot really was (None for
    measured data). sigma: (3,) [mm, mm, rad] the σ of one measured pose (x, y, phi) that every fit
    weighs it by (``inf``: not measured); None for the paper's tracker (``measure.FIT_POSE_SIGMA``).
    approach_cmd: (m, n) [rad], the command the robot came from to each pose (the joints' approach
    directions: a reducer's dead band); None: every pose from the nominal home command, the paper's
    protocol (SPEC §6).
    """

    targets: FloatArray
    alpha_cmd: FloatArray
    m1: FloatArray
    m2: FloatArray
    true_poses: FloatArray | None = None
    sigma: FloatArray | None = None
    approach_cmd: FloatArray | None = None

    def __post_init__(self) -> None:
        if self.sigma is not None:
            s = np.array(self.sigma, dtype=np.float64).reshape(-1)
            if s.shape != (3,) or not np.all(s > 0) or np.isnan(s).any():
                raise InputError(f"sigma: expected three positive σ (x [mm], y [mm], phi [rad]), got {self.sigma!r}")
            s.setflags(write=False)
            object.__setattr__(self, "sigma", s)
        targets, _ = as_batch(self.targets, 3, "targets")
        n = targets.shape[0]
        fields: dict[str, FloatArray] = {"targets": targets}
        nc = np.shape(self.alpha_cmd)[-1] if np.ndim(self.alpha_cmd) in (1, 2) else -1
        if nc < MIN_CHAINS:
            raise InputError(
                f"alpha_cmd: expected shape (m, n), one angle per chain (n >= {MIN_CHAINS}), got {np.shape(self.alpha_cmd)}"
            )
        for name, width in (("alpha_cmd", nc), ("m1", 2), ("m2", 2)):
            columns = alpha_columns(nc) if name == "alpha_cmd" else None
            fields[name] = batch_rows(getattr(self, name), width, name, n, columns=columns)
        if self.approach_cmd is not None:
            fields["approach_cmd"] = checked_approach(self.approach_cmd, nc, n)
        freeze_fields(self, fields, self.true_poses, n)

    def __len__(self) -> int:
        return int(self.targets.shape[0])

    @property
    def n_chains(self) -> int:
        """Joint angles per command: the robot's chain count."""
        return int(self.alpha_cmd.shape[1])

    @property
    def measured_poses(self) -> FloatArray:
        """Poses by Eq. 12 from m1, m2, shape (n, 3) [mm, mm, rad]."""
        return pose_from_points(self.m1, self.m2)

    @property
    def errors(self) -> FloatArray:
        """Measured minus target: (δx [mm], δy [mm], δφ [rad]), shape (n, 3); δφ wrapped to (-π, π]."""
        e = self.measured_poses - self.targets
        e[:, 2] = wrap_angle(e[:, 2])
        return e

    def subset(self, index: npt.ArrayLike) -> Measurements:
        """The rows ``index`` (an index array or boolean mask)."""
        idx = np.asarray(index)
        return Measurements(
            self.targets[idx],
            self.alpha_cmd[idx],
            self.m1[idx],
            self.m2[idx],
            None if self.true_poses is None else self.true_poses[idx],
            self.sigma,
            None if self.approach_cmd is None else self.approach_cmd[idx],
        )

    def repeat_groups(self) -> IntArray:
        """Group index of every row, shape (m,): rows of exactly equal targets (a target measured
        several times) share one, numbered 0, 1, ... by first row (:func:`fourrrr.measure.repeats.repeat_groups`);
        with ``approach_cmd``, only rows that also moved every joint the same way (a repeat approaches
        the same way, ISO 9283: a target approached from both sides is two poses where a dead band acts)."""
        if self.approach_cmd is None:
            return repeat_groups(self.targets)
        sides = approach_direction(self.alpha_cmd, self.approach_cmd)
        return repeat_groups(np.column_stack([self.targets, sides]))

    def repeatability(self) -> Repeatability | None:
        """The within-target scatter of the measured pose (robot repeatability plus tracker noise),
        pooled over the targets measured at least twice; None when none is
        (:func:`fourrrr.measure.repeats.repeatability`)."""
        return repeatability(self.errors, self.repeat_groups())

    def summary(self) -> dict[str, float]:
        """Error figures: ``n``, ``dx_min_mm``, ``dx_max_mm``, ``dy_min_mm``, ``dy_max_mm``, ``max_abs_dphi_deg``."""
        e = self.errors
        return {
            "n": len(self),
            "dx_min_mm": float(e[:, 0].min()),
            "dx_max_mm": float(e[:, 0].max()),
            "dy_min_mm": float(e[:, 1].min()),
            "dy_max_mm": float(e[:, 1].max()),
            "max_abs_dphi_deg": float(np.degrees(np.abs(e[:, 2]).max())),
        }

    def summary_line(self) -> str:
        """One line: pose count, δx/δy ranges [mm], max |δφ| [deg], and the repeatability when a
        target is measured more than once (:meth:`Repeatability.text`)."""
        s = self.summary()
        rep = self.repeatability()
        return (
            f"{s['n']} poses: dx {s['dx_min_mm']:+.4f} .. {s['dx_max_mm']:+.4f} mm "
            f"(range {s['dx_max_mm'] - s['dx_min_mm']:.4f}), dy {s['dy_min_mm']:+.4f} .. "
            f"{s['dy_max_mm']:+.4f} mm (range {s['dy_max_mm'] - s['dy_min_mm']:.4f}), "
            f"max |dphi| {s['max_abs_dphi_deg']:.4f} deg" + ("" if rep is None else f"; {rep.text()}")
        )


def run_campaign(
    robot,
    tracker: LaserTracker,
    targets: npt.ArrayLike,
    commands: npt.ArrayLike | None = None,
    *,
    model_geometry: Geometry | None = None,
    return_home: bool = True,
    mode: int = 1,
    progress: bool = True,
    approach_from: npt.ArrayLike | None = None,
) -> Measurements:
    """Measure ``robot`` at ``targets`` (n, 3) [mm, mm, rad] with ``tracker``.

    The controller only knows a model of the robot: by default it commands the inverse
    kinematics of ``model_geometry`` (default the nominal geometry of the robot's description,
    never the robot's true one; the paper's for a robot without a ``geometry``); ``commands``
    (n_poses, n_chains) [rad] overrides that (e.g. compensated commands). With
    ``return_home`` (default, the paper's Steps 2–3) the robot goes to the model's home
    command before every measured pose, so every pose is approached the same way (this
    matters with joint clearance and backlash); the home moves are not measured. ``approach_from``
    (n, 3) [mm, mm, rad]: the robot goes to the model's command of that pose before each measured
    pose instead (a plan that approaches each pose from both sides, ``measure.plan_approaches``),
    unmeasured too. A tqdm progress bar goes to stderr unless ``progress=False``.

    The campaign records where each pose was approached from (``approach_cmd``) unless every pose
    came from home (None, the paper's protocol).
    """
    t, cmds, home = campaign_commands(robot, targets, commands, model_geometry, mode)
    via = approach_commands(robot, t, approach_from, model_geometry, mode)
    true_poses, read, came_from = move_and_read(robot, cmds, home, tracker.measure, return_home, progress, via)
    m1 = np.array([r[0] for r in read]).reshape(-1, 2)
    m2 = np.array([r[1] for r in read]).reshape(-1, 2)
    approach = None if (return_home and via is None) else came_from
    return Measurements(t, cmds, m1, m2, true_poses, getattr(tracker, "pose_sigma", None), approach)


def approach_commands(
    robot, targets: FloatArray, approach_from: npt.ArrayLike | None, model_geometry: Geometry | None, mode: int
) -> FloatArray | None:
    """The model's commands (n, n_chains) [rad] of the poses ``approach_from`` (n, 3) the robot comes
    from to each of ``targets`` (n, 3); None where none are given."""
    if approach_from is None:
        return None
    a = batch_rows(approach_from, 3, "approach_from", targets.shape[0])
    return campaign_commands(robot, a, None, model_geometry, mode)[1]


def campaign_commands(
    robot, targets: npt.ArrayLike, commands: npt.ArrayLike | None, model_geometry: Geometry | None, mode: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The targets (n, 3), the commands (n, n_chains) [rad] and the home command of a campaign
    (:func:`run_campaign`'s rules)."""
    t, _ = as_batch(targets, 3, "targets")
    if model_geometry is not None:
        model = model_geometry
    else:
        true = getattr(robot, "geometry", None)
        model = true.nominal_of() if isinstance(true, Geometry) else Geometry.nominal()
    if commands is None:
        cmds = np.atleast_2d(inverse(model, t, mode=mode))
    else:
        cmds = batch_rows(commands, model.n_chains, "commands", t.shape[0], columns=alpha_columns(model.n_chains))
    return t, cmds, home_command(model, mode=mode)


def move_and_read(
    robot,
    cmds: FloatArray,
    home: FloatArray,
    read: Callable[[FloatArray], Any],
    return_home: bool,
    progress: bool,
    via: FloatArray | None = None,
) -> tuple[FloatArray, list[Any], FloatArray]:
    """Move ``robot`` to every command (from ``via``'s row first where given, else from home first
    when ``return_home``) and ``read`` the instrument at each pose reached: (the true poses (n, 3),
    the readings, the command each pose was approached from (n, n_chains) [rad]; a first pose not
    approached from anywhere is recorded as from itself, a direction of 0: no side is known, as of a
    robot just assembled, whose joints sit centred in their dead bands)."""
    n = cmds.shape[0]
    true_poses = np.empty((n, 3))
    came_from = np.empty_like(cmds)
    out: list[Any] = []
    last: FloatArray | None = None
    for j in tqdm(range(n), desc="measure", unit="pose", file=sys.stderr, disable=bar_disabled(progress), leave=False):
        if via is not None:
            robot.move(via[j])
            last = via[j]
        elif return_home:
            robot.move(home)
            last = home
        came_from[j] = cmds[j] if last is None else last
        pose = np.asarray(robot.move(cmds[j]), dtype=np.float64)
        last = cmds[j]
        true_poses[j] = pose
        out.append(read(pose))
    return true_poses, out, came_from
