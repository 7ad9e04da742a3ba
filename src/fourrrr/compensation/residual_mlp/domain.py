"""Where a learned model was trained, and the blend to the geometric fallback outside it."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
import numpy.typing as npt

from fourrrr.model.geometry import Geometry

# measured poses sit within the robot's error (< 0.4 mm, < 0.3°) of the targets that were commanded,
# so the box of the measured poses is widened by this to contain those targets [mm] (phi: pad / r, r the
# robot's orientation_arc_mm_per_rad)
DOMAIN_PAD_MM = 0.5
# outside the training poses' box, blend to the fallback model over this distance [mm]; short, because
# the structured model's error grows fast out there (paper robot, corner of the box: 20 µm at 1 mm
# out, 50 µm at 2 mm, 250 µm at 5 mm, against ~70 µm for the fallback)
DOMAIN_RAMP_MM = 3.0


def _triple(values: Iterable[Any]) -> tuple[float, float, float]:
    """``tuple(map(float, values))``, typed as the (3,) box corner it is (its length is not checked here)."""
    return cast("tuple[float, float, float]", tuple(map(float, values)))


@dataclass(frozen=True)
class Domain:
    """Where a learned model was trained: the box of the training poses, and what to command outside.

    Inside the box the learned model commands; beyond it the command is blended (raised cosine
    over ``ramp_mm``, distance with phi counted as r phi, r the robot's ``orientation_arc_mm_per_rad``) into the inverse kinematics of
    ``fallback``, the calibrated geometric model (ours), which extrapolates gracefully. Measured: without this, the structured
    model on the paper robot leaves 9 mm errors at the corners of the 160 mm square (its re-identified
    geometry and joint-error terms trade off against each other where no pose constrained them).

    lo, hi: (3,) [mm, mm, rad].
    """

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    fallback: Geometry
    ramp_mm: float = DOMAIN_RAMP_MM

    @classmethod
    def from_poses(
        cls,
        poses: npt.NDArray[np.float64],
        fallback: Geometry,
        ramp_mm: float = DOMAIN_RAMP_MM,
        pad_mm: float = DOMAIN_PAD_MM,
    ) -> Domain:
        """The box of measured poses (n, 3), widened by ``pad_mm`` (phi: pad_mm / r)."""
        p = np.asarray(poses, dtype=np.float64)
        pad = np.array([pad_mm, pad_mm, pad_mm / fallback.orientation_arc_mm_per_rad])
        return cls(_triple(p.min(axis=0) - pad), _triple(p.max(axis=0) + pad), fallback, float(ramp_mm))

    def weight(self, poses: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Weight of the learned model at poses (n, 3): 1 inside the box, 0 beyond the ramp, shape (n,)."""
        lo, hi = np.asarray(self.lo), np.asarray(self.hi)
        out = np.maximum(lo - poses, 0.0) + np.maximum(poses - hi, 0.0)
        out[:, 2] *= self.fallback.orientation_arc_mm_per_rad
        d = np.sqrt(np.sum(out**2, axis=1))
        return np.where(d >= self.ramp_mm, 0.0, 0.5 * (1.0 + np.cos(np.pi * np.minimum(d / self.ramp_mm, 1.0))))

    def to_dict(self) -> dict:
        return {
            "lo_mm_mm_rad": list(self.lo),
            "hi_mm_mm_rad": list(self.hi),
            "ramp_mm": self.ramp_mm,
            "fallback_geometry": self.fallback.to_dict(),
            "rule": "inside the box of the training poses: the learned model; beyond it, blended (raised cosine "
            "over ramp_mm, phi counted as r phi, r the robot's mean platform radius) into inverse kinematics of fallback_geometry",
        }

    @classmethod
    def from_dict(cls, d: dict) -> Domain:
        return cls(
            _triple(d["lo_mm_mm_rad"]),
            _triple(d["hi_mm_mm_rad"]),
            Geometry.from_dict(d["fallback_geometry"]),
            float(d["ramp_mm"]),
        )
