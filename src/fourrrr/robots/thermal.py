"""Thermal drift of a planar n-RRR: the robot changes while it works (the drift task of issue 26).

The hall's air temperature wanders (an Ornstein-Uhlenbeck process about the temperature the robot was
calibrated at); the robot's structure follows it with a first-order lag. Its parts grow with it:

- the base plate (aluminium) expands away from the one point where it is located, chain 1's base
  bearing (a fixed dowel there, the rest of the plate floating on slotted bolts, as a plate that must
  not buckle is mounted): every base joint O_n moves by ``ALPHA_BASE_PER_K · ΔT · (O_n - O_1)``, so
  the whole mechanism shifts against the instrument, which stands on the floor;
- the links and the platform (steel) grow by ``ALPHA_LINK_PER_K · ΔT``: L1, L2 and L3 of every chain.

That is a geometric error vector ``δd(ΔT)`` (7n,) [mm], linear in ΔT (:meth:`ThermalDrift.expansion`),
and the pose it moves the platform to for the same joint angles is ``Je_W δd``, the servo-weighted
error-transfer matrix of :mod:`fourrrr.model.error_model` at the true pose
(:meth:`ThermalDrift.pose_shift`): first order in the expansion, whose relative size αΔT ~ 1e-4 puts
the neglected second order below a nanometre. About 9 µm per kelvin at the platform, mostly the
shift of the base away from its dowel.

Time advances by ``MOVE_TIME_S`` per move (move, settle, read): an episode of 51 moves is 8.5 minutes,
the structure's time constant 30 minutes: the robot changes over episodes, not within one.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from fourrrr.model.error_model import transfer_matrix
from fourrrr.model.geometry import I_DL1, I_DL2, I_DL3, I_DXO, I_DYO, PARAMS_PER_CHAIN, Geometry

__all__ = [
    "ALPHA_BASE_PER_K",
    "ALPHA_LINK_PER_K",
    "AMBIENT_CORRELATION_S",
    "AMBIENT_SIGMA_K",
    "MOVE_TIME_S",
    "TIME_CONSTANT_S",
    "ThermalDrift",
]

FloatArray = npt.NDArray[np.float64]

ALPHA_BASE_PER_K = 23.1e-6  # linear expansion of the aluminium base plate [1/K]
ALPHA_LINK_PER_K = 11.7e-6  # linear expansion of the steel links and platform [1/K]
MOVE_TIME_S = 10.0  # time per move: drive, settle, tracker reading [s]
TIME_CONSTANT_S = 1800.0  # the structure's lag behind the air (a 20 mm aluminium plate in still air) [s]
AMBIENT_SIGMA_K = 1.5  # standard deviation of the air about the calibration temperature [K]
AMBIENT_CORRELATION_S = 4 * 3600.0  # the air's correlation time (a hall's day cycle, doors, machines) [s]


class ThermalDrift:
    """The thermal state of one robot: the air's and the structure's temperature about the calibration
    temperature [K], advanced move by move from its own seeded stream.

    :meth:`reseed` starts a new history: the robot has stood in the hall long enough to be at the air's
    temperature, which is drawn from its stationary distribution. :meth:`advance` is one move's time.
    """

    def __init__(self, seed: Any = 0):
        self.reseed(seed)

    def reseed(self, seed: Any) -> None:
        self._rng = np.random.default_rng(seed)
        self.ambient_K = float(AMBIENT_SIGMA_K * self._rng.standard_normal())
        self.temperature_K = self.ambient_K
        self.moves = 0

    def state(self) -> tuple[Any, float, float, int]:
        """Everything :meth:`restore` needs to put the drift back (a failed move takes no time)."""
        return self._rng.bit_generator.state, self.ambient_K, self.temperature_K, self.moves

    def restore(self, state: tuple[Any, float, float, int]) -> None:
        self._rng.bit_generator.state, self.ambient_K, self.temperature_K, self.moves = state

    def advance(self) -> None:
        """One move's time: the air's exact Ornstein-Uhlenbeck step, then the structure's lag."""
        decay = math.exp(-MOVE_TIME_S / AMBIENT_CORRELATION_S)
        self.ambient_K = self.ambient_K * decay + AMBIENT_SIGMA_K * math.sqrt(1.0 - decay**2) * float(
            self._rng.standard_normal()
        )
        self.temperature_K += (self.ambient_K - self.temperature_K) * (1.0 - math.exp(-MOVE_TIME_S / TIME_CONSTANT_S))
        self.moves += 1

    @staticmethod
    def expansion_per_K(geometry: Geometry) -> FloatArray:
        """The geometric error vector (7n,) [mm/K] of one kelvin (module doc)."""
        n = geometry.n_chains
        d = np.zeros((n, PARAMS_PER_CHAIN))
        base = geometry.base
        d[:, I_DXO] = ALPHA_BASE_PER_K * (base[:, 0] - base[0, 0])
        d[:, I_DYO] = ALPHA_BASE_PER_K * (base[:, 1] - base[0, 1])
        d[:, I_DL1] = ALPHA_LINK_PER_K * geometry.L1
        d[:, I_DL2] = ALPHA_LINK_PER_K * geometry.L2
        d[:, I_DL3] = ALPHA_LINK_PER_K * geometry.L3
        return d.reshape(-1)

    def expansion(self, geometry: Geometry) -> FloatArray:
        """The geometric error vector (7n,) [mm] at the structure's temperature now."""
        return self.temperature_K * self.expansion_per_K(geometry)

    def pose_shift(self, geometry: Geometry, pose: npt.ArrayLike) -> FloatArray:
        """Where the expansion moves a platform at ``pose`` (3,) [mm, mm, rad] of a robot of ``geometry``
        for the same joint angles: (δx [mm], δy [mm], δφ [rad]), shape (3,)."""
        je = transfer_matrix(geometry, np.asarray(pose, dtype=np.float64), weighted=True)
        return np.asarray(je @ self.expansion(geometry), dtype=np.float64)
