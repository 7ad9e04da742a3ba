"""The drift options of ``FourRRR-v0`` / ``PlanarRRR-v0``: a robot that changes while it works
(``drift="thermal"``, :mod:`fourrrr.robots.thermal`) and an observation of what the instrument read
last (``observe_error``), which a policy needs to follow it (``FourRRR-Drift-v0``)."""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from fourrrr.rl.spaces import FEEDBACK_SLOTS, feedback_slots
from fourrrr.robots.thermal import ThermalDrift


class DriftOptions:
    """A mixin of :class:`fourrrr_env.planar.PlanarRRREnv`: the thermal state, which outlives episodes,
    and the last measured error, which the observation may carry."""

    drift: str
    observe_error: bool
    _thermal: ThermalDrift | None
    _last_error_mm: npt.NDArray[np.float64]

    def _init_drift(self, drift: str, observe_error: bool) -> None:
        self.drift = drift
        self.observe_error = bool(observe_error)
        self._thermal = ThermalDrift(0) if drift == "thermal" else None
        self._thermal_started = False
        self._episode_thermal_state: Any = None
        self._last_error_mm = np.zeros(FEEDBACK_SLOTS)  # (δx, δy, r δφ) [mm] of the last measured move

    def _attach_drift(self, cell: Any) -> Any:
        """Give an own simulated cell the env's thermal state (one per env: it outlives the cells a
        ``randomize="geometry"`` reset builds)."""
        if self._thermal is not None:
            cell.drift = self._thermal
        return cell

    def _reseed_drift(self, seeded: bool, rng: np.random.Generator) -> None:
        """At a reset: a new thermal history when the reset is seeded (or the first), drawn from ``rng``;
        else the hall goes on. Its state at the episode's start is kept for a pickled copy's replay."""
        if self._thermal is not None:
            if seeded or not self._thermal_started:
                self._thermal.reseed(int(rng.integers(0, 2**63 - 1)))
                self._thermal_started = True
            self._episode_thermal_state = self._thermal.state()

    def _restore_drift(self, state: Any) -> None:
        if self._thermal is not None and state is not None:
            self._thermal.restore(state)
            self._thermal_started = True

    def _record_error(self, info: dict[str, Any], cell: Any, orientation_weight_mm_per_rad: float) -> None:
        """Keep the move's measured error for the next observation; a drifting robot's info tells what the
        expansion did to the move (what an oracle would know, for floors; no policy observes it)."""
        self._last_error_mm = np.array(
            [
                info["measured_error_x_mm"],
                info["measured_error_y_mm"],
                orientation_weight_mm_per_rad * np.radians(info["measured_error_phi_deg"]),
            ]
        )
        if self._thermal is not None:
            shift = np.asarray(cell.drift_shift, dtype=np.float64)
            info["thermal_shift_x_mm"], info["thermal_shift_y_mm"] = float(shift[0]), float(shift[1])

    def _error_slots(self) -> npt.NDArray[np.float32]:
        return feedback_slots(self._last_error_mm)
