"""A move of the envs' robot cell and its step info (:class:`MeasuredMoves`, a mixin of
:class:`fourrrr_env.planar.PlanarRRREnv`): the command sent, the tracker's reading, what the policy
and a renderer are told, and what becomes of the env when a move fails."""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from fourrrr.measure import optional_attribute, restores_failed_move
from fourrrr.measure.tracker import pose_points
from fourrrr.rl.spaces import HOME_POSE
from fourrrr_env.info import step_info

FloatArray = npt.NDArray[np.float64]


class MeasuredMoves:
    """``_move``: one measured move of the env's ``cell``, with the env's state it reads (the step
    ``_t``, the episode's ``_targets``, the ``instrument_view``) and the state it sets (``_failure``
    where the env must be reset, ``_last`` for render)."""

    cell: Any
    instrument_view: Any
    model_geometry: Any
    spaces: Any
    n_chains: int
    observe_error: bool
    _t: int
    _targets: Any
    _robot_seed: int
    _failure: str | None
    _thermal: Any
    _last: Any
    _record_error: Any  # DriftOptions's

    def _move(self, target: FloatArray, base_cmd: FloatArray, correction: FloatArray) -> dict[str, Any]:
        """Move the cell to ``base_cmd + correction`` (n,) [rad] for ``target`` (3,); the step's info.

        Nothing of the env changes before the cell has moved, so a cell that restores a failed
        move leaves the env as it was; any other failure demands a reset (Episode End).
        """
        cmd = base_cmd + correction
        try:
            m1, m2 = self.cell.move(cmd)
        except BaseException as exc:
            if not restores_failed_move(self.cell):
                self._failure = (
                    f"the last move failed ({type(exc).__name__}: {exc}) and the cell "
                    f"{type(self.cell).__name__} does not say it restores a failed move"
                )
            raise
        try:
            return self._moved(target, base_cmd, correction, cmd, m1, m2)
        except BaseException as exc:  # the robot has moved: the env cannot take the step back
            self._failure = f"the cell's result of the last move was refused ({type(exc).__name__}: {exc})"
            raise

    def _moved(
        self, target: FloatArray, base_cmd: FloatArray, correction: FloatArray, cmd: FloatArray, m1: Any, m2: Any
    ) -> dict[str, Any]:
        """The info of a move to ``cmd`` (n,) [rad] measured at ``m1``, ``m2`` (2,) [mm]; keeps it for render."""
        true_pose = optional_attribute(self.cell, "true_pose", (3,))
        previous = HOME_POSE if self._t == 0 else self._targets[self._t - 1]
        base_target, base_previous = np.asarray(target, dtype=np.float64), np.asarray(previous, dtype=np.float64)
        view = self.instrument_view
        if view is not None:  # the instrument's frame: its reading of the tool against the target's place there
            target, previous = view.targets(target)[0], view.targets(previous)[0]
            true_pose = None if true_pose is None else view.targets(true_pose)[0]
            if not view.reads_orientation:  # one point reads no phi: the target's stands for it (no error)
                _, m2 = pose_points(np.array([[*np.asarray(m1, dtype=np.float64).reshape(2), target[2]]]))
        info = step_info(
            step=self._t,
            target=target,
            previous=previous,
            base_cmd=base_cmd,
            correction=correction,
            cmd=cmd,
            m1=m1,
            m2=m2,
            true_pose=true_pose,
            torques=optional_attribute(self.cell, "servo_torques_Nm", (self.n_chains,)),
            model_geometry=self.model_geometry,
            robot_seed=self._robot_seed,
            orientation_weight_mm_per_rad=self.spaces.orientation_weight_mm_per_rad,
            preload_pose=None if view is None else base_target,
        )
        if view is not None:  # what the policy observes: the base-frame poses (hindsight relabels in them)
            info["base_target_pose"], info["base_previous_target_pose"] = base_target.copy(), base_previous.copy()
        if self.observe_error or self._thermal is not None:
            self._record_error(info, self.cell, self.spaces.orientation_weight_mm_per_rad)
        self._last = {
            "target": np.array(target, dtype=np.float64),
            "measured": info["measured_pose"].copy(),
            "true_pose": None if true_pose is None else true_pose.copy(),
            "info": dict(info),
        }
        return info
