"""The laser tracker (SPEC §6): two points measured per pose, and the pose from them (Eq. 12).

The tracker measures the platform centre O1' and a point O2' on the platform X' axis
``offset_mm`` from the centre (the paper's Step 3); the pose follows by Eq. 12 (x, y from O1',
phi the direction of O2' - O1', computed with ``atan2``: the paper's ``sgn(dy) acos|dx/r|`` is the
same for |phi| < 90°).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol

import numpy as np
import numpy.typing as npt

from fourrrr.errors import InputError
from fourrrr.model.kinematics import as_batch

FloatArray = npt.NDArray[np.float64]

#: Leica AT901-B repeatability per axis (paper, Fig. 10) [mm].
TRACKER_SIGMA_X_MM = 1.048e-3
TRACKER_SIGMA_Y_MM = 1.071e-3
#: Distance of the second measured point O2' from the platform centre along X' [mm].
TRACKER_OFFSET_MM = 100.0


def orientation_sigma_rad(sigma_mm: float, offset_mm: float) -> float:
    """σ of the Eq. 12 orientation from two points ``offset_mm`` apart, each read with σ ``sigma_mm``
    across the line between them (small-noise limit, phi = 0) [rad]: the one place of this formula."""
    return math.sqrt(2.0) * sigma_mm / offset_mm


class PointReader(Protocol):
    """What reads a pose as the paper's two tracker points (a :class:`LaserTracker`, or a
    :class:`~fourrrr.measure.setup.SimulatedInstrument` at its tool point in its frame)."""

    def measure(self, pose: npt.ArrayLike) -> tuple[FloatArray, FloatArray]: ...


class LaserTracker:
    """A laser tracker measuring two points on the moving platform (SPEC §6).

    sigma_x_mm, sigma_y_mm: Gaussian noise per axis on every measured point [mm] (0 for
    an ideal instrument). offset_mm: distance of O2' from the centre on the X' axis [mm].
    seed: the noise stream (anything ``numpy.random.default_rng`` accepts); the same seed
    gives the same numbers for the same sequence of calls.
    """

    def __init__(
        self,
        sigma_x_mm: float = TRACKER_SIGMA_X_MM,
        sigma_y_mm: float = TRACKER_SIGMA_Y_MM,
        offset_mm: float = TRACKER_OFFSET_MM,
        seed: int | Sequence[int] | np.random.SeedSequence | None = 0,
    ):
        for name, v in (("sigma_x_mm", sigma_x_mm), ("sigma_y_mm", sigma_y_mm)):
            if not (np.isfinite(v) and v >= 0):
                raise InputError(f"{name} must be finite and >= 0, got {v}")
        if not (np.isfinite(offset_mm) and offset_mm > 0):
            raise InputError(f"offset_mm must be finite and > 0, got {offset_mm}")
        self.sigma_x_mm = float(sigma_x_mm)
        self.sigma_y_mm = float(sigma_y_mm)
        self.offset_mm = float(offset_mm)
        self.reseed(seed)

    @classmethod
    def ideal(cls, offset_mm: float = TRACKER_OFFSET_MM) -> LaserTracker:
        """A noise-free tracker."""
        return cls(0.0, 0.0, offset_mm)

    def reseed(self, seed: int | Sequence[int] | np.random.SeedSequence | None) -> None:
        """Restart the noise stream."""
        self._rng = np.random.default_rng(seed)

    @property
    def pose_sigma(self) -> FloatArray | None:
        """The σ (3,) [mm, mm, rad] of one pose this tracker measures, which the fits of its campaign
        weigh by (``Measurements.sigma``): its axes' mean σ and Eq. 12's orientation σ. None for the
        paper's σ at the paper's offset (the fits keep ``measure.FIT_POSE_SIGMA``, the weight every
        shipped model was computed with) and for an ideal tracker (σ 0 weighs nothing: the same)."""
        s = 0.5 * (self.sigma_x_mm + self.sigma_y_mm)
        paper = (self.sigma_x_mm, self.sigma_y_mm, self.offset_mm) == (
            TRACKER_SIGMA_X_MM,
            TRACKER_SIGMA_Y_MM,
            TRACKER_OFFSET_MM,
        )
        if paper or s == 0.0:
            return None
        return np.array([s, s, orientation_sigma_rad(s, self.offset_mm)])

    @property
    def sigma_phi_rad(self) -> float:
        """Standard deviation of the Eq. 12 orientation at phi = 0 [rad] (small-noise limit)."""
        return orientation_sigma_rad(self.sigma_y_mm, self.offset_mm)

    def true_points(self, poses: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Noise-free O1', O2' for poses (3,) or (n, 3) [mm, mm, rad]; each (2,) or (n, 2) [mm]."""
        p, single = as_batch(poses, 3, "poses")
        m1, m2 = pose_points(p, self.offset_mm)
        return (m1[0], m2[0]) if single else (m1, m2)

    def measure(self, poses: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Measured O1', O2' for poses (3,) or (n, 3) [mm, mm, rad]; each (2,) or (n, 2) [mm].

        Noise is drawn as one (n, 2, 2) block [pose, point (O1', O2'), axis (x, y)].
        """
        p, single = as_batch(poses, 3, "poses")
        m1, m2 = self.true_points(p)
        noise = self._rng.standard_normal((p.shape[0], 2, 2)) * np.array([self.sigma_x_mm, self.sigma_y_mm])
        m1, m2 = m1 + noise[:, 0], m2 + noise[:, 1]
        return (m1[0], m2[0]) if single else (m1, m2)

    @staticmethod
    def pose_from_points(m1: npt.ArrayLike, m2: npt.ArrayLike) -> FloatArray:
        """Eq. 12: pose (3,) or (n, 3) [mm, mm, rad] from O1', O2' of shape (2,) or (n, 2) [mm]."""
        return pose_from_points(m1, m2)


def measure_rows(trackers: Sequence[LaserTracker], poses: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Each tracker's :meth:`LaserTracker.measure` of its pose, at once: ``trackers[j]`` reads ``poses[j]``
    (k, 3) [mm, mm, rad], drawing from its own stream what its ``measure`` draws; O1', O2' each (k, 2) [mm]."""
    p = np.asarray(poses, dtype=np.float64).reshape(len(trackers), 3)
    noise = np.empty((len(trackers), 2, 2))
    for j, t in enumerate(trackers):
        t._rng.standard_normal(out=noise[j])  # the (1, 2, 2) block its measure draws
    sigma = np.array([(t.sigma_x_mm, t.sigma_y_mm) for t in trackers]).reshape(-1, 2)
    offset = np.array([t.offset_mm for t in trackers]).reshape(-1, 1)
    noise *= sigma[:, None, :]
    m1, m2 = pose_points(p, offset)  # each row its tracker's offset (k, 1)
    return m1 + noise[:, 0], m2 + noise[:, 1]


def pose_points(poses: FloatArray, offset_mm: float | FloatArray = TRACKER_OFFSET_MM) -> tuple[FloatArray, FloatArray]:
    """Eq. 12 backwards: the points O1' = (x, y) and O2' = O1' + ``offset_mm`` e(phi) of poses (n, 3)
    [mm, mm, rad], each (n, 2) [mm] (how a pose reads as the paper's two tracker points); ``offset_mm``
    one offset, or (n, 1) one per pose."""
    m1 = poses[:, :2].copy()
    return m1, m1 + offset_mm * np.stack([np.cos(poses[:, 2]), np.sin(poses[:, 2])], axis=1)


def pose_from_points(m1: npt.ArrayLike, m2: npt.ArrayLike) -> FloatArray:
    """Eq. 12: pose (3,) or (n, 3) [mm, mm, rad] from O1', O2' of shape (2,) or (n, 2) [mm].

    x, y = O1'; phi = atan2 of O2' - O1' (in (-pi, pi]).
    """
    a, single = as_batch(m1, 2, "m1")
    b, single_b = as_batch(m2, 2, "m2")
    if a.shape != b.shape:
        raise InputError(f"m1 and m2 differ in shape: {np.shape(m1)} vs {np.shape(m2)}")
    d = b - a
    if np.any((d[:, 0] == 0) & (d[:, 1] == 0)):
        i = int(np.flatnonzero((d[:, 0] == 0) & (d[:, 1] == 0))[0])
        raise InputError(f"row {i}: O1' and O2' coincide, the orientation is undefined")
    pose = np.column_stack([a, np.arctan2(d[:, 1], d[:, 0])])
    return pose[0] if single and single_b else pose
