"""One batched move of the vector env's robots and their step infos (:class:`BatchedMoves`, a mixin of
:class:`fourrrr_env.vector.PlanarRRRVectorEnv`): all the rows' commands settled in one pass of its
:class:`fourrrr.robots.analytic_batch.AnalyticBatch`, each robot's tracker reading its pose."""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from fourrrr.measure.tracker import measure_rows
from fourrrr.robots.analytic import TORQUE_TO_NM
from fourrrr_env.info import step_infos

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
Part = tuple[IntArray, dict[str, npt.NDArray[Any]]]  # rows, and their info entries (a leading axis per row)


class BatchedMoves:
    """``_batched_move``: the rows' move in the vector env's ``_batch``, read by their ``_trackers``; a
    failure after the robots moved sets ``_failure`` (the vector env must be reset)."""

    envs: Any
    _batch: Any
    _trackers: Any
    _t: Any
    _robot_seeds: Any
    _failure: str | None
    _previous_targets: Any

    def _batched_move(self, rows: IntArray, base_cmd: FloatArray, correction: FloatArray, target: FloatArray) -> Part:
        """Move ``rows`` to ``base_cmd + correction`` (k, n) for ``target`` (k, 3); their infos (one numpy pass)."""
        batch = self._batch
        assert batch is not None
        cmd = base_cmd + correction
        pose = batch.move(rows, cmd, guess=target)  # may raise: then nothing has moved
        try:
            return rows, self._moved_infos(rows, base_cmd, correction, cmd, target, pose)
        except BaseException as exc:  # the robots have moved: the vector env cannot take the step back
            self._failure = f"the infos of a batched move failed ({type(exc).__name__}: {exc})"
            raise

    def _moved_infos(
        self,
        rows: IntArray,
        base_cmd: FloatArray,
        correction: FloatArray,
        cmd: FloatArray,
        target: FloatArray,
        pose: FloatArray,
    ) -> dict[str, npt.NDArray[Any]]:
        """The tracker's reading of the settled ``pose`` (k, 3) of ``rows`` and their infos."""
        batch = self._batch
        assert batch is not None
        m1, m2 = measure_rows([self._trackers[i] for i in rows], pose)
        t = self._t[rows]
        previous = self._previous_targets(rows)
        env = self.envs[0]
        info = step_infos(
            step=t.astype(np.int64),
            target=target,
            previous=previous,
            base_cmd=base_cmd,
            correction=correction,
            cmd=cmd,
            m1=m1,
            m2=m2,
            true_pose=pose,
            torques_Nm=batch.torque[rows] * TORQUE_TO_NM,
            model_geometry=env.model_geometry,
            robot_seed=self._robot_seeds[rows],
            orientation_weight_mm_per_rad=env.spaces.orientation_weight_mm_per_rad,
        )
        return info
