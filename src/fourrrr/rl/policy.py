"""The policy as a compensator: :class:`RLCompensator` (kind ``"rl-policy"``)."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from fourrrr.compensation import Compensator
from fourrrr.errors import InputError
from fourrrr.model.description import DEFAULT_ROBOT, RobotDescription, expect_robot
from fourrrr.model.geometry import Geometry
from fourrrr.model.kinematics import as_batch as _as_batch
from fourrrr.rl.spaces import FEEDBACK_SLOTS, HOME_POSE, feedback_slots, spaces_of

__all__ = [
    "KIND",
    "POLICY_DOMAIN_PHI_MARGIN_DEG",
    "POLICY_DOMAIN_RAMP_MM",
    "POLICY_DOMAIN_RAMP_PHI_DEG",
    "RLCompensator",
    "policy_compensator",
    "robot_of_compensator",
]

FloatArray = npt.NDArray[np.float64]

KIND = "rl-policy"
# Outside its training domain the policy's correction fades out (RLCompensator). The hindsight twins
# reach ~15 µm past the square and ~1e-4 rad (0.006°) in phi, hence the phi margin.
POLICY_DOMAIN_RAMP_MM = 3.0  # x, y distance beyond the training square over which the correction fades [mm]
POLICY_DOMAIN_PHI_MARGIN_DEG = 0.01  # |phi| beyond the training range still fully corrected [deg]
POLICY_DOMAIN_RAMP_PHI_DEG = 0.1  # then faded out over this [deg]


def policy_compensator(
    model: Any, base: Any, action_scale_rad: float, meta: dict | None = None, robot: RobotDescription | None = None
) -> Any:
    """The policy ``model`` over ``base`` as a compensator: an :class:`RLCompensator`, framed as its base is
    when the base was calibrated with a lab's instrument (a
    :class:`~fourrrr.compensation.framed.FramedCompensator`): the policy then sees base-frame poses, as
    in the env, and the targets it is given are in that instrument's frame."""
    from fourrrr.compensation.framed import FramedCompensator

    if isinstance(base, FramedCompensator):
        inner = RLCompensator(model, base.inner, action_scale_rad, meta, robot)
        return FramedCompensator(inner, base.instrument, base.registration)
    return RLCompensator(model, base, action_scale_rad, meta, robot)


def robot_of_compensator(comp: Any) -> RobotDescription | None:
    """The robot a compensator was made for (its ``geometry.robot``), None if it does not say."""
    robot = getattr(getattr(comp, "geometry", None), "robot", None)
    return robot if isinstance(robot, RobotDescription) else None


class RLCompensator:
    """Base compensator + ``action_scale_rad`` · deterministic policy(observation) (kind ``"rl-policy"``).

    ``model``: anything with SB3's ``predict(obs, deterministic=True) -> (actions, state)``: the
    :class:`~fourrrr.rl.actor.PolicyNet` of a policy file (what :func:`~fourrrr.rl.policy_file.load_policy` gives; no SB3 needed),
    or an SB3 model while training and evaluating.

    ``robot``: the robot the policy was trained for (a description; None: the base compensator's
    robot, else the paper's). Its chain count n fixes the policy's sizes
    (6 + n observations, n actions) and its description the observation's normalisation;
    ``geometry`` is the base's (its ``robot`` is this robot), else the robot's nominal geometry.

    ``command(target_poses)`` treats the rows as a sequence of moves: the observation of row i has
    row i-1 as the previous target (home (0, 0, 0) for row 0), the base compensator's command for
    row i, and the target itself, normalised exactly as the env (``FourRRR-v0``, ``PlanarRRR-v0``) does. A single (3,) target is
    a move from home. The policy is open loop: no measurement is needed to command.

    The policy has only seen targets of its training square (``workspace_half_width_mm``, from
    ``meta["env_options"]``, φ = 0): beyond it its correction fades out linearly over
    ``POLICY_DOMAIN_RAMP_MM`` (and over ``POLICY_DOMAIN_RAMP_PHI_DEG`` past ``POLICY_DOMAIN_PHI_MARGIN_DEG`` in φ), leaving
    the base alone, rather than extrapolating a correction of up to ``action_scale_rad`` per servo.
    A move from a previous target outside the domain fades the same way (the policy has not seen
    such a start either).

    A target the base cannot reach raises :class:`~fourrrr.model.kinematics.WorkspaceError` whose
    ``index`` is that target's row (0-based) in ``target_poses``, whatever rows the base reported.
    """

    kind = KIND

    def __init__(
        self,
        model: Any,
        base: Compensator,
        action_scale_rad: float,
        meta: dict | None = None,
        robot: RobotDescription | None = None,
    ):
        self.model = model
        self.base = base
        self.action_scale_rad = float(action_scale_rad)
        self.meta = dict(meta or {})
        base_robot = robot_of_compensator(base)
        # None: the base compensator's robot (the paper's, for a base that records none)
        self.robot = expect_robot(robot, "RLCompensator") if robot is not None else base_robot or DEFAULT_ROBOT
        if base_robot is not None and base_robot != self.robot:
            raise InputError(
                f"the base compensator is a model of robot {base_robot.name!r} (sha256 {base_robot.sha256[:16]}), "
                f"the policy's robot is {self.robot.name!r} (sha256 {self.robot.sha256[:16]})"
            )
        self.spaces = spaces_of(self.robot)
        base_geometry = getattr(base, "geometry", None)
        self.geometry = base_geometry if base_robot is not None else Geometry.nominal(self.robot)
        options = self.meta.get("env_options", {})
        self.domain_half_width_mm = float(options.get("workspace_half_width_mm", self.spaces.workspace_half_width_mm))
        self.domain_phi_half_range_rad = math.radians(float(options.get("phi_half_range_deg", 0.0)))
        # trained with observe_error: the policy reads the last measured error, so it commands move by move
        self.needs_feedback = bool(options.get("observe_error", False))

    def domain_weight(self, target_poses: FloatArray) -> FloatArray:
        """Share of the policy's correction applied at targets (n, 3): 1 inside the training
        domain, falling linearly to 0 over the ramps outside it; shape (n,)."""
        t = np.asarray(target_poses, dtype=np.float64).reshape(-1, 3)
        over_mm = np.max(np.abs(t[:, :2]), axis=1) - self.domain_half_width_mm
        over_phi = np.abs(t[:, 2]) - self.domain_phi_half_range_rad - math.radians(POLICY_DOMAIN_PHI_MARGIN_DEG)
        w_xy = np.clip(1.0 - over_mm / POLICY_DOMAIN_RAMP_MM, 0.0, 1.0)
        w_phi = np.clip(1.0 - over_phi / math.radians(POLICY_DOMAIN_RAMP_PHI_DEG), 0.0, 1.0)
        return w_xy * w_phi

    def command(self, target_poses: npt.ArrayLike, previous: npt.ArrayLike | None = None) -> FloatArray:
        """Commands (n_chains,) or (m, n_chains) [rad] for targets (3,) or (n, 3) visited in order (see the class doc);
        ``previous``: the pose the robot is at before row 0 (default home)."""
        self._refuse_open_loop()
        t, single = _as_batch(target_poses, 3, "target_poses")
        start = HOME_POSE if previous is None else np.asarray(previous, dtype=np.float64).reshape(3)
        out = self._commands(t, np.vstack([start[None, :], t[:-1]]))
        return out[0] if single else out

    def command_from(self, target_poses: npt.ArrayLike, previous_poses: npt.ArrayLike) -> FloatArray:
        """Commands (n, n_chains) [rad] for targets (n, 3), row i approached from ``previous_poses[i]`` (n, 3)
        [mm, mm, rad] rather than from the row before (e.g. home before every pose, as
        ``pipeline.evaluate`` moves)."""
        self._refuse_open_loop()
        t, _ = _as_batch(target_poses, 3, "target_poses")
        prev, _ = _as_batch(previous_poses, 3, "previous_poses")
        if prev.shape != t.shape:
            raise InputError(f"previous_poses has {prev.shape[0]} rows for {t.shape[0]} targets")
        return self._commands(t, prev)

    def _refuse_open_loop(self) -> None:
        if self.needs_feedback:
            raise InputError(
                "this policy observes the last measured error (trained with observe_error, e.g. on "
                "FourRRR-Drift-v0): it commands one move at a time, command_next(target, previous, "
                "last_error_mm), not a list of targets"
            )

    def command_next(
        self, target_pose: npt.ArrayLike, previous_pose: npt.ArrayLike, last_error_mm: npt.ArrayLike
    ) -> FloatArray:
        """The command (n_chains,) [rad] of one move to ``target_pose`` (3,) from ``previous_pose`` (3,)
        [mm, mm, rad] of a policy that reads the last measured error: ``last_error_mm`` (3,) (δx [mm], δy
        [mm], r δφ [mm], r the robot's orientation weight) of the move just made (home's at the start),
        as the env observes it. A policy that does not read it ignores it."""
        t, _ = _as_batch(target_pose, 3, "target_pose")
        prev, _ = _as_batch(previous_pose, 3, "previous_pose")
        err = np.asarray(last_error_mm, dtype=np.float64).reshape(-1)
        if err.shape != (FEEDBACK_SLOTS,) or not np.all(np.isfinite(err)):
            raise InputError(
                f"last_error_mm: expected {FEEDBACK_SLOTS} finite numbers (δx, δy, r δφ) [mm], got {err!r}"
            )
        return self._commands(t[:1], prev[:1], err[None, :] if self.needs_feedback else None)[0]

    def _commands(self, t: FloatArray, prev: FloatArray, last_error_mm: FloatArray | None = None) -> FloatArray:
        """Base command + scaled deterministic action for targets (n, 3) approached from prev (n, 3)
        (``last_error_mm`` (n, 3): the reading a feedback policy observes)."""
        n = self.robot.n_chains
        base = np.asarray(self._base_commands(t, prev), dtype=np.float64).reshape(t.shape[0], n)
        obs = self.spaces.normalise(t, prev, base)
        if last_error_mm is not None:
            obs = np.concatenate([obs, feedback_slots(last_error_mm)], axis=-1)
        action, _ = self.model.predict(obs, deterministic=True)
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(t.shape[0], n), -1.0, 1.0)
        weight = np.minimum(self.domain_weight(t), self.domain_weight(prev))
        return base + self.action_scale_rad * weight[:, None] * a

    def _base_commands(self, t: FloatArray, prev: FloatArray | None = None) -> FloatArray:
        """The base's commands (n, n_chains) [rad] for targets (n, 3); an unreachable target is a
        WorkspaceError naming *its* row of ``t``. A base whose model depends on each joint's approach
        (a residual model with the backlash term) commands each target from the base's command of its
        ``prev`` (n, 3) pose, as the env's episodes do."""
        from fourrrr.model.kinematics import WorkspaceError

        base: Any = self.base
        try:
            if prev is not None and getattr(base, "direction_dependent", False):
                return base.command(t, approach=base.command(prev))
            return self.base.command(t)
        except WorkspaceError as exc:
            first = exc
        # A base may number the rows of a subset it commanded (the residual MLP's fallback does), so
        # its index is not trusted: the base is row-wise, so the first unreachable row is the
        # shortest failing prefix, found by bisection (log2(n) calls, on the error path only).
        good, bad = 0, t.shape[0]  # t[:good] commands, t[:bad] does not
        while bad - good > 1:
            mid = (good + bad) // 2
            try:
                self.base.command(t[:mid])
                good = mid
            except WorkspaceError:
                bad = mid
        try:
            self.base.command(t[bad - 1 : bad])
        except WorkspaceError as exc:
            x, y, phi = t[bad - 1]
            raise WorkspaceError(
                f"target_poses row {bad - 1} (x={x:.6g} mm, y={y:.6g} mm, phi={phi:.6g} rad) is out "
                f"of reach of chain {exc.chain} (base compensator {self.base.kind})",
                chain=exc.chain,
                index=bad - 1,
            ) from None
        # not row-wise after all: the base's own words, without a row that may be wrong
        raise WorkspaceError(str(first), chain=first.chain, index=None) from None

    def save(self, path: str | os.PathLike) -> Path:
        """Write the policy files (:func:`save_policy`); needs ``meta["base_file"]``. Returns the JSON.
        The SB3 training zip is written only when ``model`` is an SB3 model."""
        from fourrrr.rl.policy_file import WRITTEN_BY_SAVE, save_policy

        return save_policy(
            self.model,
            path,
            base_file=self.meta["base_file"],
            algorithm=self.meta["algorithm"],
            action_scale_rad=self.action_scale_rad,
            extra={k: v for k, v in self.meta.items() if k not in WRITTEN_BY_SAVE},
        )
